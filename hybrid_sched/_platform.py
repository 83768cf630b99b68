"""Platform workarounds, in one place: process start time, immediate exit, OpenBLAS threads.

Each works around a measured cost on the shared 2-core Linux machine and
degrades to a plain behaviour elsewhere. The module imports only the
standard library (the CLI imports it before anything heavy). It is named
``_platform`` so that running a file of this folder as a script cannot
shadow the standard library's :mod:`platform`.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache

MAX_PLAUSIBLE_AGE_S = 60.0
"""A process age above this is not start-up (a long-lived test process); :func:`process_age_s` gives 0."""


def process_age_s() -> float:
    """Seconds since this process started (Linux ``/proc/self/stat``), 0 where unknown.

    The interpreter's start-up and the package imports run before the CLI's
    first line; ``--time-limit`` counts them too. Field 22 of
    ``/proc/self/stat`` (``starttime``) is in clock ticks since boot; the
    command name before it may hold spaces and parentheses, so the fields are
    counted from the last ``)``.
    """
    try:
        with open("/proc/self/stat", "rb") as f:
            after_name = f.read().rsplit(b")", 1)[1].split()
        start = int(after_name[19]) / os.sysconf("SC_CLK_TCK")
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - start
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0
    return age if 0.0 <= age < MAX_PLAUSIBLE_AGE_S else 0.0


def exit_now(code: int) -> None:
    """Flush stdout, stderr and logging, then end the process at once (:func:`os._exit`).

    Skips interpreter teardown: a solver's helper thread may still run (the
    ``hybrid`` solver imports OR-Tools in the background), and tearing down
    numpy, OR-Tools and HiGHS cost 0.5-0.7 s on the loaded 2-core machine,
    past ``--time-limit``. Only for a process entry point (the console script,
    a bench worker) whose output is all written.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    logging.shutdown()
    os._exit(code)


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")
"""The environment variables from which numpy's bundled OpenBLAS takes its thread count, first one first."""


def prefer_one_blas_thread() -> bool:
    """Before numpy's first import: start OpenBLAS with one thread, unless the user set its thread count.

    For ``hybrid-sched solve``: OpenBLAS starts its thread pool when numpy is imported, which cost
    0.05-0.08 s of the start-up on the loaded 2-core machine (``import numpy`` 0.145 s against 0.085 s
    with one thread), and ``--time-limit`` counts it. The solvers do not use BLAS threads: the policy's
    matrix products run on one thread anyway (:func:`one_blas_thread`), the MIP and CP-SAT solvers have
    threads of their own. Sets ``OPENBLAS_NUM_THREADS=1`` (for this process) and returns True, or
    changes nothing and returns False when numpy is imported already or any of
    :data:`BLAS_THREAD_VARIABLES` is set.
    """
    if "numpy" in sys.modules or any(name in os.environ for name in BLAS_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True


@lru_cache(maxsize=1)
def _openblas_set_threads_local() -> Callable[[int], int] | None:
    """numpy's ``openblas_set_num_threads_local`` (returns the previous count), or None when not found."""
    import ctypes

    import numpy as np

    libdir = os.path.join(os.path.dirname(os.path.dirname(os.path.realpath(np.__file__))), "numpy.libs")
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
        for path in paths:
            if path.startswith(libdir):
                fn = getattr(ctypes.CDLL(path), "openblas_set_num_threads_local", None)
                if fn is not None:
                    fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                    return fn
    except OSError:
        pass
    return None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block's numpy BLAS calls on one thread (this thread only), restored afterwards.

    On the shared 2-core machine a two-thread OpenBLAS call waits for both
    cores, which made one policy decision on a 1000-task instance take 0.6 s
    instead of a few ms. Without numpy's bundled OpenBLAS (another BLAS, no
    ``/proc``) the block runs unchanged.
    """
    set_threads = _openblas_set_threads_local()
    if set_threads is None:
        yield
        return
    before = set_threads(1)
    try:
        yield
    finally:
        set_threads(before)
