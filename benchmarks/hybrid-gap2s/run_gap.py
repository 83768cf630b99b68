"""``hybrid-sched solve --time-limit T`` on every instance of a suite with proven optima: gap, status, wall, start-up.

Each solve is one process (``python -m hybrid_sched.cli``, start-up inside the limit), one at a time, run
from ``--tree`` (a copy of the packages, first on the path). ``--busy N`` starts N ``yes > /dev/null``
processes for the run and ends them (by their pid) afterwards.

    python benchmarks/hybrid-gap2s/run_gap.py instances/small --optima instances/small/optima.csv \\
        --solvers hybrid,ls --time-limit 2 --busy 2 --out busy2.jsonl
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("suite")
    ap.add_argument("--optima", required=True)
    ap.add_argument("--solvers", default="hybrid")
    ap.add_argument("--time-limit", type=float, default=2.0)
    ap.add_argument("--busy", type=int, default=0)
    ap.add_argument("--tree", default=".")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    optima = {r["instance"]: float(r["optimal_objective"]) for r in csv.DictReader(open(args.optima))
              if r.get("optimal_objective") not in (None, "")}
    files = sorted(p for p in Path(args.suite).glob("*.json") if p.stem in optima)
    tree = os.path.abspath(args.tree)
    env = dict(os.environ, PYTHONPATH=tree)
    busy = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(args.busy)]
    rows = []
    try:
        load0 = open("/proc/loadavg").read().split()[:3]
        for solver in args.solvers.split(","):
            for f in files:
                with tempfile.TemporaryDirectory() as tmp:
                    out = os.path.join(tmp, "s.json")
                    start = time.perf_counter()
                    proc = subprocess.run([sys.executable, "-m", "hybrid_sched.cli", "solve", str(f.resolve()),
                                           "--solver", solver, "--time-limit", str(args.time_limit), "--output", out],
                                          cwd=tree, env=env, capture_output=True, text=True, check=False)
                    wall = time.perf_counter() - start
                    doc = json.load(open(out)) if os.path.exists(out) else {}
                obj, opt = doc.get("objective"), optima[f.stem]
                st = doc.get("stats") or {}
                row = {"instance": f.stem, "solver": solver, "rc": proc.returncode, "status": doc.get("status"),
                       "objective": obj, "optimal": opt,
                       "gap_pct": None if obj is None else 100 * (obj - opt) / abs(opt), "wall_s": round(wall, 3),
                       "first_incumbent_s": st.get("first_incumbent_s"), "best_source": st.get("best_source"),
                       "full": (st.get("full") or {}).get("status"), "mip": st.get("mip"),
                       "load": open("/proc/loadavg").read().split()[0]}
                rows.append(row)
                print(json.dumps(row), flush=True)
        load1 = open("/proc/loadavg").read().split()[:3]
    finally:
        for p in busy:
            p.kill()
            p.wait()
    with open(args.out, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
    for solver in args.solvers.split(","):
        gaps = [r["gap_pct"] for r in rows if r["solver"] == solver]
        none = sum(g is None for g in gaps)
        got = [g for g in gaps if g is not None]
        print(f"SUMMARY {solver} T={args.time_limit} busy={args.busy}: {len(gaps)} instances, "
              f"{none} without a schedule, mean gap {sum(got) / max(1, len(got)):.3f} %, "
              f"max {max(got, default=0):.3f} %, "
              f"optimal claimed {sum(r['status'] == 'optimal' for r in rows if r['solver'] == solver)}, "
              f"max wall {max(r['wall_s'] for r in rows if r['solver'] == solver):.2f} s; load {load0} -> {load1}")


if __name__ == "__main__":
    main()
