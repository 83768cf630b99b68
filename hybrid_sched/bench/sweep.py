"""The sweep: which cells still have to run, and recording them as they finish.

:func:`run_sweep` is the same for every backend: it locks the output folder
(one bench writes to it at a time), skips the cells already in
``results.jsonl`` (resume), hands the others to a backend
(:mod:`hybrid_sched.bench.process`: worker processes on this machine;
:mod:`hybrid_sched.bench.ray_backend`: Ray tasks on a local or a running
cluster) and appends each record the backend reports, in the driver only,
with a progress bar on stderr. The top level imports only the standard
library.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_sched.bench.cells import Cell
from hybrid_sched.bench.results import FAILED_STATUSES, RESULTS_FILE, append_record, read_results
from hybrid_sched.errors import InputError

log = logging.getLogger(__name__)

BACKENDS = ("process", "ray")

def run_sweep(cells: Sequence[Cell], out_dir: str | os.PathLike, *, jobs: int = 1, workers: int = 1,
              deterministic: bool = False, watchdog_factor: float = 1.5, watchdog_grace_s: float = 10.0,
              retry_failed: bool = False, progress: bool = True, backend: str = "process",
              address: str | None = None) -> list[dict[str, Any]]:
    """Run the cells not yet in ``out_dir/results.jsonl``; return every record of the grid.

    Parameters
    ----------
    cells
        The grid (see :func:`hybrid_sched.bench.cells.build_grid`).
    out_dir
        Folder of ``results.jsonl`` (created if missing).
    jobs
        Cells at a time (worker processes, or Ray tasks in flight).
    watchdog_factor, watchdog_grace_s
        A cell still running ``watchdog_factor * time_limit_s + watchdog_grace_s``
        seconds after it started is killed and recorded as ``timeout``.
    retry_failed
        Also rerun the cells recorded as ``error`` or ``timeout`` (the new
        record supersedes the old one).
    backend
        ``process`` or ``ray``.
    address
        The Ray cluster to join (``ray.init(address=...)``); None starts a
        local one. Only for ``backend="ray"``.

    Raises
    ------
    InputError
        When another bench holds the folder, or the backend is unknown or not installed.

    Notes
    -----
    The process backend's workers come from a ``multiprocessing`` forkserver,
    which re-imports the parent's ``__main__`` module: call this from the CLI
    or a script file, not from code read on stdin.
    """
    import fcntl

    if backend not in BACKENDS:
        raise InputError(f"--backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "ray":
        from hybrid_sched.bench import ray_backend

        ray_backend.require_ray()  # before the folder is touched: a missing extra is bad input
        run_cells = ray_backend.run_cells
    else:
        if address is not None:
            raise InputError("--address: only with --backend ray")
        from hybrid_sched.bench import process

        run_cells = process.run_cells
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = out / RESULTS_FILE
    lock = open(out / ".lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise InputError("--out: another bench is writing to this folder", str(out)) from None
    try:
        done = {r["key"]: r for r in read_results(results)}
        todo = [c for c in cells if c.key not in done
                or (retry_failed and done[c.key].get("status") in FAILED_STATUSES)]
        todo = list(dict.fromkeys(todo))
        log.info("%d cells, %d already recorded, %d to run", len(cells), len(cells) - len(todo), len(todo))
        logs = out / ".cells"
        logs.mkdir(exist_ok=True)
        failures = 0
        bar = tqdm(total=len(todo), desc="bench", unit="cell", file=sys.stderr, disable=not progress,
                   mininterval=0.5, dynamic_ncols=True)

        def record(rec: dict[str, Any]) -> bool:
            nonlocal failures
            append_record(results, rec)
            done[rec["key"]] = rec
            failed = rec["status"] in FAILED_STATUSES
            if failed:
                failures += 1
                log.warning("%s: %s: %s", rec["key"], rec["status"], rec["error"])
            bar.update(1)
            bar.set_postfix(failed=failures, refresh=False)
            return failed

        try:
            if todo:
                kwargs = {"address": address} if backend == "ray" else {}
                run_cells(todo, record, jobs=jobs, workers=workers, deterministic=deterministic,
                          watchdog_factor=watchdog_factor, watchdog_grace_s=watchdog_grace_s, log_dir=logs,
                          **kwargs)
        finally:
            bar.close()
        try:
            logs.rmdir()
        except OSError:
            pass
        return [done[c.key] for c in dict.fromkeys(cells)]
    finally:
        lock.close()
