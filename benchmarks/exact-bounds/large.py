"""cpsat (and mip) on the 1000-task instances at --time-limit 2 and 10: wall, peak RSS, exit, status.

cpsat used to spend 32-40 s building its circuit model on these files at any
limit; now it builds no circuit model above ``solvers.cpsat.MAX_CIRCUIT_ARCS``
arcs (50 AGVs x 1001^2 = 50 M here) and returns the rule plan as feasible.
mip refuses them (exit 2: above its arc cap). Appends to ``large.md`` beside
this script.

Usage (from the repository root)::

    python benchmarks/exact-bounds/large.py [--limits 2,10] [--repeat 2]
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FILES = [HERE.parents[1] / "instances" / "large" / f"large-wh100x100-t1000a50-s{s}.json" for s in (400, 401)]


def _run_module():
    spec = importlib.util.spec_from_file_location("exact_bounds_run", HERE / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", default="2,10")
    ap.add_argument("--solvers", default="cpsat,mip")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    run = _run_module()
    started = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    load0 = os.getloadavg()
    lines = []
    for path in FILES:
        for limit in (float(t) for t in args.limits.split(",")):
            for solver in args.solvers.split(","):
                for _ in range(args.repeat):
                    r = run.run_one(path, solver, limit)
                    rt = "" if r["runtime_s"] is None else f"{r['runtime_s']:.2f}"
                    lines.append(f"| {path.stem} | {solver} | {limit:g} | {r['wall_s']:.2f} | {rt} | "
                                 f"{r['peak_rss_mb']:.0f} | {r['exit']} | {r['status']} | {r['load_1min']} | "
                                 f"{'yes' if r['ok'] else '**no**'} |")
                    print(lines[-1], file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    head = [
        "",
        f"## Run of {started}",
        "",
        f"- command: `python benchmarks/exact-bounds/large.py {' '.join(sys.argv[1:])}`".replace(" `", " `"),
        f"- commit {os.environ.get('BENCH_COMMIT') or run._git('rev-parse', '--short', 'HEAD')}",
        (f"- load average at start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, at end "
         f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} ({os.cpu_count()} cores)"),
        "",
        "| instance | solver | T | wall s | solver s | peak RSS MB | exit | status | load | ok |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    out = HERE / "large.md"
    if not out.exists():
        out.write_text("# cpsat and mip on the 1000-task instances\n\nWritten by `large.py` (see its docstring); "
                       "`ok`: within 1.1 T + 1 s, under 1 GB, exit 0/3/4 or a refusal naming the cap.\n")
    with out.open("a") as fh:
        fh.write("\n".join(head + lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
