"""Start-up of ``hybrid-sched solve``: seconds from process start to the first incumbent, and where they go.

Runs ``python -m hybrid_sched.cli solve INSTANCE --solver S --time-limit T`` ``--repeat`` times per tree
(``--tree DIR`` puts DIR first on PYTHONPATH: a copy of an older commit's packages, for a before/after in one
invocation; the trees take turns run by run), and prints per run the wall time of the whole process and, when
the solution's stats have it, ``first_incumbent_s`` (process age when the rule plan existed), then the median
per tree.

    python benchmarks/hybrid-startup/measure.py --tree /tmp/before --tree . --repeat 7 INSTANCE...
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

CONSOLE_SCRIPT = os.path.join(os.path.dirname(sys.executable), "hybrid-sched")
"""The installed ``hybrid-sched`` command beside this interpreter (``--entry script``)."""


def run_once(tree: str, instance: str, solver: str, limit: float, entry: str = "module") -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.abspath(tree) + os.pathsep + env.get("PYTHONPATH", "")
    # module: python -m hybrid_sched.cli (cwd: -m puts it first on sys.path); script: the console script,
    # whose imports come from PYTHONPATH (the tree) before the installed package
    head = [sys.executable, "-m", "hybrid_sched.cli"] if entry == "module" else [sys.executable, CONSOLE_SCRIPT]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "sol.json")
        start = time.perf_counter()
        proc = subprocess.run(head + ["solve", instance, "--solver", solver, "--time-limit", str(limit),
                                      "--output", out], env=env, capture_output=True, text=True, check=False,
                              cwd=tree)
        wall = time.perf_counter() - start
        doc = json.load(open(out)) if os.path.exists(out) else {}
    stats = doc.get("stats") or {}
    return {"rc": proc.returncode, "wall_s": round(wall, 3), "status": doc.get("status"),
            "objective": doc.get("objective"), "first_incumbent_s": stats.get("first_incumbent_s"),
            "stderr": proc.stderr.strip()[-200:]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("instances", nargs="+")
    ap.add_argument("--tree", action="append", required=True)
    ap.add_argument("--solver", default="hybrid")
    ap.add_argument("--time-limit", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--entry", choices=("module", "script"), default="module",
                    help="python -m hybrid_sched.cli (default) or the hybrid-sched console script")
    args = ap.parse_args()
    print("load average:", open("/proc/loadavg").read().split()[:3], flush=True)
    for instance in args.instances:
        runs: dict[str, list[dict]] = {tree: [] for tree in args.tree}
        for _ in range(args.repeat):  # the trees take turns run by run (a load change hits both)
            for tree in args.tree:
                runs[tree].append(run_once(tree, os.path.abspath(instance), args.solver, args.time_limit,
                                           args.entry))
                print(json.dumps({"tree": tree, "instance": os.path.basename(instance), **runs[tree][-1]}),
                      flush=True)
        for tree, rows in runs.items():
            fi = [r["first_incumbent_s"] for r in rows if r["first_incumbent_s"] is not None]
            print(f"MEDIAN tree={tree} {os.path.basename(instance)} solver={args.solver} T={args.time_limit} "
                  f"entry={args.entry}: "
                  f"wall {statistics.median(r['wall_s'] for r in rows):.3f} s"
                  + (f", first incumbent {statistics.median(fi):.3f} s ({min(fi):.3f}-{max(fi):.3f})" if fi else "")
                  + f", {sum(r['rc'] == 0 for r in rows)} of {len(rows)} with a schedule", flush=True)
    print("load average:", open("/proc/loadavg").read().split()[:3], flush=True)


if __name__ == "__main__":
    main()
