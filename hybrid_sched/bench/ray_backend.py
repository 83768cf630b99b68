"""The Ray backend: the same cells as Ray tasks, on a local cluster or a running one (``--address``).

Each cell is one Ray task (``num_cpus=1``, never retried) that starts the
cell in a subprocess of its own (:mod:`hybrid_sched.bench.worker`) and runs
there exactly what a process-backend worker runs
(:func:`hybrid_sched.bench.cells.cell_in_worker`), so the time limit, the
memory isolation and the record are the same; only the timing fields differ.
At most ``jobs`` tasks are in flight (on a running cluster, at most its CPU
count, so that no task waits in Ray's queue while its watchdog runs). The
driver, and only the driver, appends the records to ``OUT/results.jsonl``;
a worker node needs no access to ``OUT``, only to the instance files (at the
same path, relative to the same working directory) and the same install of
the project. The log of a failed cell comes back with its result and is kept
in ``OUT/.cells/``, as under the process backend.

Watchdog: a task still unfinished ``watchdog_factor * time_limit_s +
watchdog_grace_s`` seconds after it was submitted is cancelled with
``ray.cancel(ref, force=True)`` (which kills its Ray worker process; the
cell's subprocess dies with it, :func:`hybrid_sched.bench.worker.die_with_parent`)
and recorded as ``timeout`` with the process backend's text. A task that
fails in Ray itself (its worker or node lost) is recorded as ``error``.

``ray`` is imported only when this backend runs (the optional extra
``pip install 'hybrid-sched[ray]'``). The top level imports only the
standard library.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_sched.bench.cells import (
    BACKSTOP_S,
    Cell,
    base_record,
    failed_record,
    log_path_for,
    read_log,
    tail_of_log,
    timeout_record,
    watchdog_limit_s,
)
from hybrid_sched.bench.results import FAILED_STATUSES, Record
from hybrid_sched.errors import InputError

log = logging.getLogger(__name__)

RAY_EXTRA = "pip install 'hybrid-sched[ray]'"
OBJECT_STORE_BYTES = 200 * 1024**2
"""Object store of a local cluster: records are a few kB, the default (30 % of memory) is waste."""
LOG_RETURN_CHARS = 64_000
"""At most this much of a failed cell's log comes back to the driver."""
ENV_PREFIX = "HYBRID_SCHED_"
"""The driver's environment variables with this prefix (e.g. ``HYBRID_SCHED_EXTRA_SOLVERS``) and its
``PYTHONPATH`` reach every cell, as they reach a process-backend worker."""


def require_ray():
    """The ``ray`` module, or an :class:`InputError` naming the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise InputError(f"--backend ray: the ray package is not installed ({RAY_EXTRA})") from None
    return ray


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse an ``--address`` where nothing listens (``ray.init`` would retry for minutes).

    ``HOST:PORT`` and ``ray://HOST:PORT`` are tried with a TCP connection of
    at most ``timeout_s`` seconds; ``auto`` and an address without a port are
    left to Ray.

    Raises
    ------
    InputError
        When the address is empty, its port is not a number, or nothing answers there.
    """
    import socket

    if not address.strip():
        raise InputError("--address: empty (HOST:PORT of the cluster's head, e.g. 10.0.0.1:6379)")
    rest = address.split("://", 1)[-1]
    if rest == "auto" or ":" not in rest:
        return
    host, _, port = rest.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--address: expected HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise InputError(f"--address: no Ray cluster answers at {address} ({why})") from None


def run_in_subprocess(cell: Cell, workers: int, deterministic: bool, backstop_s: float, cwd: str,
                      env: dict[str, str], parent: str) -> dict[str, Any]:
    """The body of a cell's Ray task: run the cell in a subprocess and return what came of it.

    Returns ``{"record", "exitcode", "log", "elapsed"}``: the record the
    cell wrote (None when the subprocess died without one), the exit code,
    the log when the cell failed, and the seconds from the subprocess's start
    to its exit.
    """
    import json
    import platform
    import shutil
    import subprocess
    import sys
    import tempfile

    if not os.path.isdir(cwd):
        rec = base_record(cell)
        rec.update(status="error", wall_s=0.0,
                   error=f"working directory {cwd} of the driver ({parent}) does not exist on {platform.node()}")
        return {"record": rec, "exitcode": None, "log": "", "elapsed": 0.0}
    _remove_orphaned_dirs(tempfile.gettempdir())
    tmp = tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{os.getpid()}-")
    try:
        log_path, result_path, spec_path = (os.path.join(tmp, n) for n in ("cell.log", "record.pkl", "spec.json"))
        with open(spec_path, "w", encoding="utf-8") as fh:
            json.dump({"cell": dataclasses.asdict(cell), "workers": workers, "deterministic": deterministic,
                       "backstop_s": backstop_s, "log_path": log_path, "result_path": result_path,
                       "parent_pid": os.getpid()}, fh)
        t0 = time.monotonic()
        with open(log_path, "wb") as out:  # what the subprocess says before it takes over its own log
            proc = subprocess.Popen([sys.executable, "-m", "hybrid_sched.bench.worker", spec_path], cwd=cwd,
                                    env={**os.environ, **env}, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        try:
            code = proc.wait(timeout=backstop_s + BACKSTOP_S)
        except subprocess.TimeoutExpired:  # the backstop itself failed: nothing else ends the cell
            proc.kill()
            code = proc.wait()
        elapsed = time.monotonic() - t0
        rec = None
        if os.path.exists(result_path):
            import pickle

            with open(result_path, "rb") as fh:
                rec = pickle.load(fh)
        failed = rec is None or rec.get("status") in FAILED_STATUSES
        text = read_log(log_path)[-LOG_RETURN_CHARS:] if failed else ""
        return {"record": rec, "exitcode": code, "log": text, "elapsed": elapsed}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_TMP_PREFIX = "hybrid-sched-cell-"


def _remove_orphaned_dirs(root: str) -> None:
    """Remove the folders of cells whose Ray worker is gone (a task cancelled with ``force=True`` does
    not clean up after itself); a folder is named after the pid of the worker that made it."""
    import shutil

    if not os.path.isdir("/proc/self"):  # no way to tell a live worker here
        return
    try:
        names = [n for n in os.listdir(root) if n.startswith(_TMP_PREFIX)]
    except OSError:
        return
    for name in names:
        pid = name[len(_TMP_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not os.path.exists(f"/proc/{pid}"):
            shutil.rmtree(os.path.join(root, name), ignore_errors=True)


def _ready() -> bool:
    return True


def _init(ray, address: str | None, jobs: int) -> None:
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        ray.init(num_cpus=jobs, include_dashboard=False, object_store_memory=OBJECT_STORE_BYTES, **quiet)
        return
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise InputError(f"--address: cannot join a Ray cluster at {address!r}: {exc}".splitlines()[0]) from None


def _slots(ray, address: str | None, jobs: int) -> int:
    """Tasks in flight: ``jobs``, or fewer on a running cluster with fewer CPUs (a task waiting in Ray's
    queue would spend its watchdog time there)."""
    if address is None:
        return max(1, jobs)
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if 0 < cpus < jobs:
        log.warning("--jobs %d: the cluster has %d CPUs; running %d cells at a time", jobs, cpus, cpus)
        return cpus
    return max(1, jobs)


def _outcome(ray, ref, cell: Cell, t_submit: float, log_dir: Path) -> dict[str, Any]:
    """The record of a finished task (the log of a failed cell is written to ``log_dir``)."""
    try:
        out = ray.get(ref)
    except Exception as exc:  # the task failed in Ray itself: its worker or its node was lost
        rec = base_record(cell)
        first = (str(exc).strip().splitlines() or [""])[0]
        rec.update(status="error", wall_s=time.monotonic() - t_submit,
                   error=f"ray task failed: {type(exc).__name__}: {first}"[:600])
        return rec
    rec = out["record"]
    if rec is None:
        rec = failed_record(cell, out["exitcode"], tail_of_log(out["log"]), out["elapsed"])
    else:
        rec = dict(rec)
        rec["wall_s"] = out["elapsed"]  # as under the process backend: worker start to exit
    if out["log"]:
        with open(log_path_for(log_dir, cell), "w", encoding="utf-8") as fh:
            fh.write(out["log"])
    return rec


def run_cells(todo: Sequence[Cell], record: Record, *, jobs: int, workers: int, deterministic: bool,
              watchdog_factor: float, watchdog_grace_s: float, log_dir: Path, address: str | None = None) -> None:
    """Run ``todo`` as Ray tasks, ``jobs`` in flight, and hand each record to ``record``.

    Starts a local cluster of ``jobs`` CPUs (no dashboard, a 200 MiB object
    store, worker output not forwarded) or joins the one at ``address``, and
    shuts it down (or disconnects) at the end. When interrupted, the tasks in
    flight are cancelled.
    """
    import platform

    ray = require_ray()
    _init(ray, address, jobs)
    running: dict[Any, tuple[Cell, float]] = {}
    try:
        slots = _slots(ray, address, jobs)
        # Workers up before the first watchdog starts (a Ray worker takes seconds to start on a loaded machine).
        ray.get([ray.remote(num_cpus=1)(_ready).remote() for _ in range(min(slots, len(todo)))])
        task = ray.remote(num_cpus=1, max_retries=0)(run_in_subprocess)
        cwd = os.getcwd()
        env = {k: v for k, v in os.environ.items() if k.startswith(ENV_PREFIX) or k == "PYTHONPATH"}
        parent = platform.node()
        pending = list(reversed(todo))

        def limit(cell: Cell) -> float:
            return watchdog_limit_s(cell, watchdog_factor, watchdog_grace_s)

        while pending or running:
            while pending and len(running) < slots:
                cell = pending.pop()
                ref = task.remote(cell, workers, deterministic, limit(cell) + BACKSTOP_S, cwd, env, parent)
                running[ref] = (cell, time.monotonic())
            next_kill = min(t + limit(c) for c, t in running.values())
            refs = list(running)
            ready, _ = ray.wait(refs, num_returns=1, timeout=max(0.0, min(next_kill - time.monotonic(), 1.0)))
            if ready:
                ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
            for ref in ready:
                cell, t_submit = running.pop(ref)
                record(_outcome(ray, ref, cell, t_submit, log_dir))
            now = time.monotonic()
            for ref, (cell, t_submit) in list(running.items()):
                if now - t_submit < limit(cell):
                    continue
                del running[ref]
                if ray.wait([ref], timeout=0)[0]:  # finished just in time
                    record(_outcome(ray, ref, cell, t_submit, log_dir))
                    continue
                ray.cancel(ref, force=True)
                record(timeout_record(cell, now - t_submit, watchdog_factor, watchdog_grace_s))
    finally:
        for ref in running:  # interrupted: leave no cell behind
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or already lost
                pass
        ray.shutdown()
