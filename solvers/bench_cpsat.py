"""Benchmark: CP-SAT time to proven optimality on a folder of instances.

Usage::

    python -m solvers.bench_cpsat instances/small --time-limit 60 --out benchmarks/cpsat-small/cpsat_proofs.csv
    python -m solvers.bench_cpsat --from benchmarks/cpsat-small/cpsat_proofs.csv --optima instances/small/optima.csv

Every ``*.json`` instance of the folder (sorted by name) is solved once by
:class:`solvers.cpsat.CpSatSolver`; one CSV row per instance is written (and
flushed) as soon as it is solved, progress goes to stderr. The CSV starts
with ``#`` comment lines naming the command, the machine (CPU count, load
average at start and end, OR-Tools version) and the date, so that the file
says how its figures were made.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import logging
import os
import platform
import statistics
import sys
import time
from pathlib import Path

logger = logging.getLogger(__name__)

COLUMNS = ["instance", "num_tasks", "num_agvs", "status", "objective", "bound", "certified_gap",
           "proof_time_s", "cp_status", "time_resolution", "delta_t", "num_workers"]


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return "n/a"


def run(folder: Path, time_limit_s: float, out: Path, workers: int, seed: int, command: str) -> list[dict]:
    """Solve every instance of ``folder`` and write the CSV to ``out``; return the rows."""
    from ortools import __version__ as ortools_version

    from hybrid_sched.instance import load_instance
    from solvers.base import Budget
    from solvers.cpsat import CpSatSolver

    files = sorted(p for p in folder.glob("*.json") if not p.name.endswith(".expected.json"))
    if not files:
        raise SystemExit(f"bench_cpsat: {folder}: no *.json instances")
    rows: list[dict] = []
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        fh.write(f"# command: {command}\n")
        fh.write(f"# date: {datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds')}\n")
        fh.write(f"# machine: {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}, "
                 f"ortools {ortools_version}; load average at start (1/5/15 min): {_load()}\n")
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        fh.flush()
        for path in files:
            ci = load_instance(path)
            t0 = time.perf_counter()
            sol = CpSatSolver().solve(ci, Budget(time_limit_s=time_limit_s, workers=workers), seed=seed)
            wall = time.perf_counter() - t0
            row = {
                "instance": path.stem,
                "num_tasks": ci.num_tasks,
                "num_agvs": ci.num_agvs,
                "status": sol.status,
                "objective": "" if sol.objective is None else f"{sol.objective:.9g}",
                "bound": "" if sol.bound is None else f"{sol.bound:.9g}",
                "certified_gap": "" if sol.stats.get("certified_gap") is None else f"{sol.stats['certified_gap']:.3g}",
                "proof_time_s": f"{wall:.3f}",
                "cp_status": sol.stats.get("cp_status"),
                # absent when the circuit model never ran (the route model proved first, or no time)
                "time_resolution": "" if "time_resolution" not in sol.stats else f"{sol.stats['time_resolution']:g}",
                "delta_t": "" if "delta_t" not in sol.stats else f"{sol.stats['delta_t']:.3g}",
                "num_workers": sol.stats.get("num_workers"),
            }
            writer.writerow(row)
            fh.flush()
            rows.append(row)
            print(f"{path.stem}: {sol.status} {row['objective']} in {wall:.2f} s", file=sys.stderr)
        proved = [float(r["proof_time_s"]) for r in rows if r["status"] in ("optimal", "infeasible")]
        summary = (f"# proved {len(proved)}/{len(rows)}"
                   + (f"; proof time min {min(proved):.2f} s, median {statistics.median(proved):.2f} s, "
                      f"max {max(proved):.2f} s" if proved else ""))
        fh.write(summary + "\n")
        fh.write(f"# load average at end (1/5/15 min): {_load()}\n")
    print(summary.lstrip("# "), file=sys.stderr)
    return rows


OPTIMA_COLUMNS = ["instance", "num_tasks", "num_agvs", "optimal_objective", "status", "proof_time_s", "command"]


def read_results(path: Path) -> tuple[list[dict], str]:
    """Rows and the ``# command:`` line of a result file written by :func:`run`."""
    lines = path.read_text().splitlines()
    command = next((ln[len("# command: "):] for ln in lines if ln.startswith("# command: ")), "")
    body = [ln for ln in lines if not ln.startswith("#")]
    return list(csv.DictReader(body)), command


def write_optima(rows: list[dict], command: str, path: Path) -> int:
    """Write the proven rows (``optimal`` or ``infeasible``) as an optima table; return how many."""
    proved = [r for r in rows if r["status"] in ("optimal", "infeasible")]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=OPTIMA_COLUMNS)
        writer.writeheader()
        for r in proved:
            writer.writerow({"instance": r["instance"], "num_tasks": r["num_tasks"], "num_agvs": r["num_agvs"],
                             "optimal_objective": r["objective"], "status": r["status"],
                             "proof_time_s": r["proof_time_s"], "command": command})
    return len(proved)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m solvers.bench_cpsat", description=__doc__.split("\n\n")[0])
    p.add_argument("folder", type=Path, nargs="?", help="folder of instance files")
    p.add_argument("--time-limit", type=float, default=60.0, help="seconds per instance (default 60)")
    p.add_argument("--out", type=Path, help="CSV file to write")
    p.add_argument("--optima", type=Path, help="also write the table of proven optima here")
    p.add_argument("--from", dest="from_csv", type=Path, help="take the rows from this result file (no solving)")
    p.add_argument("--workers", type=int, default=2, help="CP-SAT workers (default 2)")
    p.add_argument("--seed", type=int, default=0, help="CP-SAT random seed (default 0)")
    args = p.parse_args(argv)
    if args.from_csv is not None:
        if args.optima is None:
            p.error("--from needs --optima")
        rows, command = read_results(args.from_csv)
    else:
        if args.folder is None or args.out is None:
            p.error("give FOLDER and --out (or --from with --optima)")
        command = "python -m solvers.bench_cpsat " + " ".join(sys.argv[1:] if argv is None else argv)
        rows = run(args.folder, args.time_limit, args.out, args.workers, args.seed, command)
    if args.optima is not None:
        count = write_optima(rows, command, args.optima)
        print(f"{args.optima}: {count} proven of {len(rows)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
