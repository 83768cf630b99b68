"""Solve every instance of a suite with ``hybrid-sched solve`` and write its optima table.

``python benchmarks/test-suites/solve_suite.py SUITE_DIR|FILE... --solver cpsat --time-limit 120 --raw RAW_DIR
--out SUITE_DIR/optima.csv``

Each instance is solved by one ``hybrid-sched solve`` process (one at a time);
its solution JSON goes to ``RAW_DIR/NAME.json``. The table has the columns
``hybrid_sched.references.read_reference_table`` reads (``instance``,
``optimal_objective``, ``status``) plus the bound, the command's wall time and
the command: ``status`` is the solver's (``optimal`` and ``infeasible`` with a
proof only; ``feasible`` keeps the best objective found and its bound, which
the reader treats as best known, not optimal; ``unknown``: no schedule).
With ``--existing``, solutions already in ``RAW_DIR`` are read, not re-solved.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

COLUMNS = ("instance", "num_tasks", "num_agvs", "optimal_objective", "status", "bound", "gap_pct",
           "wall_s", "command")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("suite", nargs="+", help="a suite folder, or instance files")
    p.add_argument("--solver", default="cpsat")
    p.add_argument("--time-limit", type=float, default=120.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--raw", required=True, help="folder for the solution JSON files")
    p.add_argument("--out", required=True, help="the table to write")
    p.add_argument("--existing", action="store_true", help="reuse solutions already in --raw")
    a = p.parse_args(argv)
    raw = Path(a.raw)
    raw.mkdir(parents=True, exist_ok=True)
    rows = []
    paths = [q for s in a.suite for q in (sorted(Path(s).glob("*.json")) if Path(s).is_dir() else [Path(s)])]
    for path in paths:
        doc = json.loads(path.read_text())
        sol_path = raw / path.name
        cmd = ["hybrid-sched", "solve", str(path), "--solver", a.solver, "--time-limit", f"{a.time_limit:g}",
               "--workers", str(a.workers), "--no-paths", "--output", str(sol_path)]
        wall = None
        if not (a.existing and sol_path.exists()):
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if proc.returncode not in (0, 3, 4):
                print(f"{path}: exit {proc.returncode}: {proc.stderr.strip()}", file=sys.stderr)
                return 1
        sol = json.loads(sol_path.read_text())
        status, obj, bound = sol["status"], sol["objective"], sol["bound"]
        if status == "unknown" or status == "infeasible":
            obj = None
        gap = None
        if obj is not None and bound is not None:
            gap = 100.0 * (obj - bound) / max(1.0, abs(obj))
        row = {"instance": doc["name"], "num_tasks": len(doc["tasks"]), "num_agvs": len(doc["agvs"]),
               "optimal_objective": "" if obj is None else obj,
               "status": status, "bound": "" if bound is None else bound,
               "gap_pct": "" if gap is None else round(gap, 3),
               "wall_s": round(wall if wall is not None else sol["runtime_s"], 3), "command": shlex.join(cmd)}
        rows.append(row)
        print(f"{doc['name']}: {status} objective {obj} bound {bound} ({row['wall_s']} s)", file=sys.stderr)
    with open(a.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    proven = sum(r["status"] in ("optimal", "infeasible") for r in rows)
    print(f"{' '.join(a.suite)}: {proven} of {len(rows)} proven (optimal or infeasible)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
