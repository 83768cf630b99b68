"""One cell in a process of its own, started by a Ray task: ``python -m hybrid_sched.bench.worker SPEC.json``.

The Ray backend does not solve inside the Ray worker: each task starts this
module as a subprocess, so that a cell gets the same isolation as under the
process backend (its own memory, its own log, :func:`os._exit` past any
thread a solver left behind, a backstop that ends it when nobody is
watching) and runs the same :func:`hybrid_sched.bench.cells.cell_in_worker`.
The spec (JSON, written by :func:`hybrid_sched.bench.ray_backend.run_in_subprocess`)
holds the cell, the budget flags, the backstop, the log path, the result
path and the parent's pid; the record is written to the result path with
:mod:`pickle` (the same object the process backend sends through its pipe).
"""

from __future__ import annotations

import importlib
import json
import os
import pickle
import sys

from hybrid_sched._platform import exit_now
from hybrid_sched.bench.cells import PRELOAD, Cell, cell_in_worker

PR_SET_PDEATHSIG = 1
"""``prctl`` option of Linux: the signal this process gets when its parent thread ends."""


def die_with_parent(parent_pid: int) -> None:
    """End this process (SIGKILL) when its parent ends: a Ray task cancelled with ``force=True`` kills
    its worker process, and the cell it started must not outlive it. Linux only; elsewhere the
    backstop of :func:`hybrid_sched.bench.cells.cell_in_worker` ends an orphaned cell."""
    import signal

    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # the parent ended before prctl took effect
        os._exit(1)


def main(spec_path: str) -> None:
    with open(spec_path, encoding="utf-8") as fh:
        spec = json.load(fh)
    die_with_parent(int(spec["parent_pid"]))
    for module in PRELOAD:  # what a process-backend worker has from its forkserver: not on the cell's clock
        importlib.import_module(module)
    cell = Cell(**spec["cell"])
    rec = cell_in_worker(cell, spec["log_path"], int(spec["workers"]), bool(spec["deterministic"]),
                         float(spec["backstop_s"]))
    tmp = spec["result_path"] + ".tmp"
    with open(tmp, "wb") as fh:
        pickle.dump(rec, fh)
    os.replace(tmp, spec["result_path"])  # the parent reads a complete record or none
    exit_now(0)  # a thread a solver left behind must not keep the worker alive


if __name__ == "__main__":
    main(sys.argv[1])
