"""The command line of ``hybrid-sched bench``: its arguments and :func:`cmd_bench`.

The top level imports only the standard library (the CLI builds its parser
from :func:`add_bench_arguments` on every call).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from hybrid_sched.bench.cells import build_grid, discover
from hybrid_sched.bench.results import FAILED_STATUSES
from hybrid_sched.bench.summary import merge_references, read_reference, write_summary
from hybrid_sched.bench.sweep import BACKENDS, run_sweep
from hybrid_sched.errors import InputError


def _time_limits(text: str) -> list[float]:
    import argparse

    out = []
    for part in text.split(","):
        try:
            v = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected seconds (comma-separated), got {part!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be finite numbers > 0, got {part!r}")
        out.append(v)
    return out


def add_bench_arguments(p) -> None:
    """The arguments of ``hybrid-sched bench``."""
    p.add_argument("suites", nargs="*", metavar="SUITE", help="folders of instance files, or instance files")
    p.add_argument("--solvers", default="rule", help="comma-separated solver names (default rule)")
    p.add_argument("--time-limit", type=_time_limits, action="append", metavar="T[,T...]",
                   help="seconds per cell, comma-separated or repeated for a sweep over budgets (default 10)")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 per instance and solver (default 1)")
    p.add_argument("--jobs", "-j", type=int, default=1, help="cells run at a time (default 1)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker threads per cell for solvers that use them (default 1)")
    p.add_argument("--deterministic", action="store_true", help="ask solvers for reproducible runs")
    p.add_argument("--out", "-o", help="output folder (results.jsonl, summary.md/.csv, plots/)")
    p.add_argument("--reference", action="append", default=[], metavar="FILE.csv",
                   help="table of best known / optimal values (columns instance,best_known[,optimal] or "
                   "optimal_objective); may repeat")
    p.add_argument("--summarize", metavar="DIR", help="only regenerate the summary of DIR/results.jsonl")
    p.add_argument("--retry-failed", action="store_true", help="rerun cells recorded as error or timeout")
    p.add_argument("--watchdog-factor", type=float, default=1.5,
                   help="a cell is killed after FACTOR x time limit + GRACE seconds (default 1.5)")
    p.add_argument("--watchdog-grace", type=float, default=10.0, help="see --watchdog-factor (default 10)")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="where cells run: worker processes on this machine (default), or Ray tasks "
                   "(needs the extra: pip install 'hybrid-sched[ray]')")
    p.add_argument("--address", metavar="ADDR",
                   help="with --backend ray: the running cluster to join (e.g. HEAD:6379; default: start a "
                   "local one with --jobs CPUs)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _log_command(out_dir: str) -> None:
    """Append the exact command line to ``OUT/commands.txt`` (kept out of the summary: a resumed
    sweep has two commands and the same summary)."""
    import shlex

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    prog = "hybrid-sched" if Path(sys.argv[0]).name in ("hybrid-sched", "cli.py", "__main__.py") else sys.argv[0]
    line = f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}  cwd={shlex.quote(os.getcwd())}  " \
           f"{shlex.join([prog, *sys.argv[1:]])}\n"
    with open(Path(out_dir) / "commands.txt", "a", encoding="utf-8") as fh:
        fh.write(line)


def cmd_bench(args) -> int:
    """Run ``hybrid-sched bench``: exit 0 when every cell ran, 1 when one failed, 2 on bad input."""
    reference = merge_references(read_reference(f) for f in args.reference)
    if args.summarize:
        if args.suites:
            raise InputError("--summarize DIR takes no SUITE arguments")
        summary = write_summary(args.summarize, reference, plots=not args.no_plots)
        print(f"{args.summarize}: summary of {sum(r['cells'] for r in summary['rows'])} cells written "
              f"(summary.md, summary.csv)", file=sys.stderr)
        return 0
    if not args.suites:
        raise InputError("SUITE: give at least one folder or instance file (or --summarize DIR)")
    if not args.out:
        raise InputError("--out: required (the folder of results.jsonl)")
    if args.seeds < 1 or args.jobs < 1 or args.workers < 0:
        raise InputError("--seeds and --jobs must be >= 1, --workers >= 0")
    if not (args.watchdog_factor >= 1 and args.watchdog_grace >= 0):
        raise InputError("--watchdog-factor must be >= 1 and --watchdog-grace >= 0")
    if args.address is not None and args.backend != "ray":
        raise InputError("--address: only with --backend ray")
    if args.backend == "ray":
        from hybrid_sched.bench.ray_backend import check_address, require_ray

        require_ray()
        if args.address is not None:
            check_address(args.address)
    from solvers import available

    names = [s.strip() for s in args.solvers.split(",") if s.strip()]
    unknown = [s for s in names if s not in available()]
    if not names or unknown:
        raise InputError(f"--solvers: unknown solver(s) {unknown} (choose from {', '.join(available())})")
    limits = list(dict.fromkeys(t for group in (args.time_limit or [[10.0]]) for t in group))
    _log_command(args.out)
    cells = build_grid(discover(args.suites), list(dict.fromkeys(names)), range(args.seeds), limits)
    records = run_sweep(cells, args.out, jobs=args.jobs, workers=args.workers, deterministic=args.deterministic,
                        watchdog_factor=args.watchdog_factor, watchdog_grace_s=args.watchdog_grace,
                        retry_failed=args.retry_failed, progress=not args.no_progress, backend=args.backend,
                        address=args.address)
    write_summary(args.out, reference, plots=not args.no_plots)
    failed = [r for r in records if r["status"] in FAILED_STATUSES]
    print(f"{args.out}: {len(records)} cells, {len(failed)} failed; summary in "
          f"{os.path.join(args.out, 'summary.md')}", file=sys.stderr)
    for r in failed[:5]:
        print(f"  {r['key']}: {r['status']}: {r['error']}", file=sys.stderr)
    return 1 if failed else 0
