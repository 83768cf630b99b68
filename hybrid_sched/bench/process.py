"""The process backend: every cell in its own worker process on this machine, under a watchdog.

Workers come from a ``multiprocessing`` forkserver, preloaded with the domain
modules so that a cell does not pay the interpreter start-up, at most
``jobs`` at a time. A cell still running ``watchdog_factor * time_limit_s +
watchdog_grace_s`` seconds after its worker started is killed (SIGKILL) and
recorded as ``timeout``; a worker that dies without sending its record (a
signal, a nonzero exit) is recorded as ``error`` with the tail of its log.
The top level imports only the standard library.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_sched._platform import exit_now
from hybrid_sched.bench.cells import (
    BACKSTOP_S,
    PRELOAD,
    Cell,
    cell_in_worker,
    failed_record,
    log_path_for,
    read_log,
    tail_of_log,
    timeout_record,
    watchdog_limit_s,
)
from hybrid_sched.bench.results import Record


def _cell_main(cell: Cell, conn, log_path: str, workers: int, deterministic: bool, backstop_s: float) -> None:
    """Body of a worker process: solve, send the record, exit."""
    rec = cell_in_worker(cell, log_path, workers, deterministic, backstop_s)
    conn.send(rec)
    conn.close()
    exit_now(0)  # a thread a solver left behind must not keep the worker alive


@dataclass
class _Running:
    cell: Cell
    proc: Any
    conn: Any
    t_start: float
    log_path: str
    record: dict | None = None


def run_cells(todo: Sequence[Cell], record: Record, *, jobs: int, workers: int, deterministic: bool,
              watchdog_factor: float, watchdog_grace_s: float, log_dir: Path) -> None:
    """Run ``todo`` in worker processes, ``jobs`` at a time, and hand each record to ``record``.

    The log of a cell that did not fail is removed from ``log_dir``. When
    interrupted (Ctrl-C, an exception), the running workers are killed.
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    pending = list(reversed(todo))
    running: list[_Running] = []
    try:
        while pending or running:
            while pending and len(running) < max(1, jobs):
                cell = pending.pop()
                limit = watchdog_limit_s(cell, watchdog_factor, watchdog_grace_s)
                log_path = log_path_for(log_dir, cell)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_cell_main, args=(cell, send, log_path, workers, deterministic,
                                                            limit + BACKSTOP_S), daemon=False)
                proc.start()
                send.close()
                running.append(_Running(cell, proc, recv, time.monotonic(), log_path))
            now = time.monotonic()
            next_kill = min(r.t_start + watchdog_limit_s(r.cell, watchdog_factor, watchdog_grace_s)
                            for r in running)
            wait([r.proc.sentinel for r in running] + [r.conn for r in running if r.record is None],
                 timeout=max(0.0, min(next_kill - now, 1.0)))
            still: list[_Running] = []
            for r in running:
                rec = _collect(r, watchdog_factor, watchdog_grace_s)
                if rec is None:
                    still.append(r)
                    continue
                r.conn.close()  # a long sweep must not run out of file descriptors
                r.proc.close()
                if not record(rec):
                    try:
                        os.unlink(r.log_path)
                    except OSError:
                        pass
            running = still
    finally:
        for r in running:  # interrupted: leave no worker behind
            r.proc.kill()
            r.proc.join(5)


def _receive(r: _Running) -> None:
    """Read the worker's record if it has sent one (a worker that died mid-send sent none)."""
    if r.record is None:
        try:
            if r.conn.poll():
                r.record = r.conn.recv()
        except Exception:  # EOF, a cut pickle: the exit code tells what happened
            pass


def _collect(r: _Running, factor: float, grace: float) -> dict | None:
    """The record of a finished (or overdue) cell, or None while it runs."""
    _receive(r)
    elapsed = time.monotonic() - r.t_start
    if r.proc.is_alive():
        if elapsed < watchdog_limit_s(r.cell, factor, grace):
            return None
        r.proc.kill()
        r.proc.join(5)
        if r.record is not None:  # finished just in time, was exiting
            return _finish(r, elapsed)
        return timeout_record(r.cell, elapsed, factor, grace)
    r.proc.join()
    _receive(r)
    if r.record is not None:
        return _finish(r, elapsed)
    return failed_record(r.cell, r.proc.exitcode, tail_of_log(read_log(r.log_path)), elapsed)


def _finish(r: _Running, elapsed: float) -> dict:
    rec = dict(r.record)  # type: ignore[arg-type]
    rec["wall_s"] = elapsed  # measured by the parent: worker start to exit
    return rec
