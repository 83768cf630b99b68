"""The benchmark harness: ``hybrid-sched bench``.

A sweep is the grid *instance x solver x seed x time limit*. Every cell runs
in a process of its own, at most ``jobs`` at a time, under a hard wall-clock
watchdog of ``watchdog_factor * time_limit_s + watchdog_grace_s`` seconds
after which the driver kills it. The driver, and only the driver, appends
one JSON line per finished cell to ``OUT/results.jsonl`` (one ``write`` of a
complete line, then flush and fsync), so that a sweep killed at any moment
loses at most the cells that were running, and a rerun skips every cell
already recorded.

Cell statuses: the solver's ``optimal | feasible | infeasible | unknown``;
``refused`` (the solver declined the instance, e.g. brute force above its size
cap: not a failure); ``error`` (an exception, a nonzero exit, a signal, or a
solution the checker rejects) and ``timeout`` (killed by the watchdog). Both
of the last two are failures: the sweep goes on and exits with code 1.

One module per concern:

- :mod:`~hybrid_sched.bench.cells`: the grid (:class:`Cell`, :func:`discover`,
  :func:`build_grid`) and what one cell does (:func:`run_cell`, the record);
- :mod:`~hybrid_sched.bench.results`: ``results.jsonl``, read and appended;
- :mod:`~hybrid_sched.bench.sweep`: :func:`run_sweep`, resume and recording,
  the same for both backends;
- :mod:`~hybrid_sched.bench.process`: the process backend (``--backend
  process``, the default): a ``multiprocessing`` forkserver worker per cell;
- :mod:`~hybrid_sched.bench.ray_backend` and :mod:`~hybrid_sched.bench.worker`:
  the Ray backend (``--backend ray [--address ADDR]``): a Ray task per cell,
  which runs the cell in a subprocess;
- :mod:`~hybrid_sched.bench.summary`: the summary files, a pure function of
  ``results.jsonl`` (definitions there);
- :mod:`~hybrid_sched.bench.cli`: the arguments and :func:`cmd_bench`.

Every module's top level imports only the standard library (the CLI imports
this package to build its parser); numpy, the solvers, tqdm and ray are
imported where they are used.
"""

from __future__ import annotations

from hybrid_sched.bench.cells import Cell, build_grid, cell_key, discover, host_info, run_cell
from hybrid_sched.bench.cli import add_bench_arguments, cmd_bench
from hybrid_sched.bench.results import FAILED_STATUSES, RESULTS_FILE, VALID_STATUSES, append_record, read_results
from hybrid_sched.bench.summary import (
                                        INSTANCE_COLUMNS,
                                        PAIR_COLUMNS,
                                        SUMMARY_COLUMNS,
                                        TIE_TOLERANCE,
                                        TIMING_COLUMNS,
                                        Reference,
                                        instance_references,
                                        merge_references,
                                        read_reference,
                                        summarize,
                                        write_summary,
)
from hybrid_sched.bench.sweep import BACKENDS, run_sweep
from hybrid_sched.errors import InputError

__all__ = [
    "BACKENDS", "FAILED_STATUSES", "INSTANCE_COLUMNS", "PAIR_COLUMNS", "RESULTS_FILE", "SUMMARY_COLUMNS",
    "TIE_TOLERANCE", "TIMING_COLUMNS", "VALID_STATUSES", "Cell", "InputError", "Reference", "add_bench_arguments",
    "append_record", "build_grid", "cell_key", "cmd_bench", "discover", "host_info", "instance_references",
    "merge_references", "read_reference", "read_results", "run_cell", "run_sweep", "summarize", "write_summary",
]
