"""The cells of a sweep: the grid, and what one cell does in its worker process.

A cell solves like ``hybrid-sched solve --time-limit T``: the solver comes
from the registry (:func:`solvers.get_solver`) and gets the CLI's
:class:`solvers.Budget` (deadline = start + ``T`` minus the CLI's output
reserve; loading and compiling the instance count against it). One
difference: the clock starts after the solver's module is imported
(``import_s`` in the record; OR-Tools takes 1-1.5 s to import on the 2-core
development machine, which would otherwise leave CP-SAT no search time at
``T = 2``), so that short budgets measure the algorithm, not the import. The
solution is re-checked with :func:`hybrid_sched.solution.check_solution`
before it is recorded.

Both backends (:mod:`hybrid_sched.bench.process`, :mod:`hybrid_sched.bench.ray_backend`)
run a cell through :func:`cell_in_worker` in a process of its own and turn a
worker that died or overran into a record with :func:`failed_record` or
:func:`timeout_record`, so that a cell's record does not depend on the backend
(apart from the timing fields). The top level imports only the standard library.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_sched.errors import InputError

OUTPUT_RESERVE_S = 0.25
"""Seconds kept back from the time limit, as in ``hybrid-sched solve``."""
BACKSTOP_S = 5.0
"""Seconds past the watchdog limit after which a worker whose parent is gone ends itself."""
_SKIP_SUFFIXES = (".expected.json", ".solution.json")


# -- the grid -------------------------------------------------------------------

@dataclass(frozen=True)
class Cell:
    """One run of the sweep: an instance file, a solver, a seed, a time limit."""

    suite: str
    instance_path: str
    solver: str
    seed: int
    time_limit_s: float

    @property
    def instance_file(self) -> str:
        return Path(self.instance_path).name.removesuffix(".json")

    @property
    def key(self) -> str:
        """What identifies the cell in ``results.jsonl`` (independent of the working directory)."""
        return cell_key(self.suite, self.instance_file, self.solver, self.seed, self.time_limit_s)


def cell_key(suite: str, instance_file: str, solver: str, seed: int, time_limit_s: float) -> str:
    """The resume key ``suite/instance|solver|seed=N|T=T``."""
    return f"{suite}/{instance_file}|{solver}|seed={int(seed)}|T={float(time_limit_s):g}"


def _is_instance_file(path: Path) -> bool:
    from hybrid_sched.schema import INSTANCE_FORMAT

    if path.name.endswith(_SKIP_SUFFIXES):
        return False
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return True  # let the cell report why it cannot be read
    return isinstance(doc, dict) and doc.get("format") == INSTANCE_FORMAT


def discover(suites: Sequence[str]) -> list[tuple[str, str]]:
    """The instance files of the suites, as ``(suite name, path)`` pairs.

    A folder contributes its ``*.json`` instance files (not recursively;
    files of another format, e.g. ``*.expected.json``, are skipped) under the
    folder's name; a single file counts under its parent folder's name.

    Raises
    ------
    InputError
        When a suite path does not exist or a folder holds no instance file.
    """
    out: list[tuple[str, str]] = []
    for s in suites:
        p = Path(s)
        if p.is_dir():
            files = sorted(f for f in p.glob("*.json") if _is_instance_file(f))
            if not files:
                raise InputError("SUITE: folder holds no instance file (*.json)", s)
            name = p.resolve().name
            out.extend((name, str(f)) for f in files)
        elif p.is_file():
            out.append((p.resolve().parent.name, str(p)))
        else:
            raise InputError("SUITE: no such file or folder", s)
    seen: dict[str, str] = {}
    for suite, path in out:
        k = f"{suite}/{Path(path).name}"
        if k in seen and os.path.realpath(seen[k]) != os.path.realpath(path):
            raise InputError(f"SUITE: two instance files share the key {k!r} ({seen[k]} and {path})")
        seen[k] = path
    return list(dict.fromkeys(out))


def build_grid(instances: Sequence[tuple[str, str]], solvers: Sequence[str], seeds: Sequence[int],
               time_limits: Sequence[float]) -> list[Cell]:
    """Every cell, time limit outermost (short budgets finish first)."""
    return [Cell(suite, path, solver, seed, t)
            for t in time_limits for suite, path in instances for solver in solvers for seed in seeds]


# -- one cell (runs in the worker process) ---------------------------------------

def host_info() -> dict[str, Any]:
    """Where a cell ran: host name, platform, Python, CPU count and model."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"hostname": platform.node(), "platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "cpu": cpu}


def base_record(cell: Cell) -> dict[str, Any]:
    return {"key": cell.key, "suite": cell.suite, "instance": cell.instance_file,
            "instance_file": cell.instance_file, "instance_path": cell.instance_path, "solver": cell.solver,
            "seed": cell.seed, "time_limit_s": cell.time_limit_s, "status": None, "objective": None,
            "bound": None, "runtime_s": None, "wall_s": None, "import_s": None, "metrics": None, "completion_std": None,
            "num_tasks": None, "num_agvs": None, "violations": [], "error": None, "host": host_info(),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


PRELOAD = ("hybrid_sched.bench", "hybrid_sched.instance", "hybrid_sched.compiled",
           "hybrid_sched.evaluator", "hybrid_sched.solution", "scipy.sparse.csgraph", "networkx",
           "solvers", "solvers.rule", "solvers.brute")
"""Modules a worker has imported before its cell's clock starts: the process backend's forkserver
imports them once, a Ray cell's subprocess before it runs the cell, so that neither backend's cells
pay for them (no solver that starts threads or holds native state at import: those are imported by
the cell itself)."""


def run_cell(cell: Cell, *, workers: int = 1, deterministic: bool = False,
             record: dict[str, Any] | None = None) -> dict[str, Any]:
    """Solve one cell and return its record (raises on solver or input errors).

    The budget's clock starts once the solver's module is imported (recorded
    as ``import_s``); loading and compiling the instance count against it,
    as in ``hybrid-sched solve``. The deadline is that start plus
    ``time_limit_s`` minus the CLI's ``OUTPUT_RESERVE_S``.

    Parameters
    ----------
    cell
        What to run.
    workers, deterministic
        Passed to the :class:`solvers.Budget`, as ``hybrid-sched solve`` does.
    record
        Filled in place as the cell goes (so that a failing cell keeps what
        was known, e.g. ``import_s``); a new one when None.
    """
    import numpy as np

    from hybrid_sched.errors import SolverRefusedError
    from hybrid_sched.instance import load_instance
    from hybrid_sched.solution import check_solution, solution_to_dict
    from solvers import Budget, get_solver
    from solvers.guard import solve_within

    rec = base_record(cell) if record is None else record
    t_import = time.monotonic()
    solver = get_solver(cell.solver)
    t0 = time.monotonic()
    rec["import_s"] = t0 - t_import
    deadline = t0 + cell.time_limit_s - OUTPUT_RESERVE_S
    ci = load_instance(cell.instance_path)
    rec.update(instance=ci.instance.name, num_tasks=ci.num_tasks, num_agvs=ci.num_agvs)
    budget = Budget(time_limit_s=max(0.0, deadline - time.monotonic()), deadline=deadline,
                    workers=workers, deterministic=deterministic)
    try:
        sol = solve_within(solver, ci, budget, seed=cell.seed)  # as the CLI: distances bound to the deadline
    except SolverRefusedError as exc:
        rec.update(status="refused", error=str(exc), wall_s=time.monotonic() - t0)
        return rec
    doc = solution_to_dict(ci, sol, paths=False)
    rec.update(status=sol.status, objective=sol.objective, bound=sol.bound, runtime_s=sol.runtime_s,
               metrics=doc["metrics"], violations=doc["violations"][:20], stats=_small(doc.get("stats")))
    if sol.evaluation is not None:
        done = sol.evaluation.completion[~np.isnan(sol.evaluation.completion)]
        rec["completion_std"] = float(np.std(done)) if done.size else None
        # The outside checker's view: the file a user would get re-checks against the evaluator.
        check = check_solution(ci, doc, f"{cell.solver} on {cell.instance_path}")
        if check.problems:
            rec.update(status="error", error=f"solution check failed: {check.problems[0]}"
                       + (f" (and {len(check.problems) - 1} more)" if len(check.problems) > 1 else ""))
    rec["wall_s"] = time.monotonic() - t0
    return rec


def _small(stats: Any, limit: int = 4000) -> Any:
    """Solver stats if their JSON is short, else only their scalar entries."""
    if not isinstance(stats, dict):
        return None
    try:
        if len(json.dumps(stats, allow_nan=False)) <= limit:
            return stats
    except (TypeError, ValueError):
        pass
    return {k: v for k, v in stats.items()
            if isinstance(v, (int, str, bool)) or (isinstance(v, float) and math.isfinite(v))}


def error_text(exc: BaseException) -> str:
    import traceback

    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"



def cell_in_worker(cell: Cell, log_path: str, workers: int, deterministic: bool, backstop_s: float) -> dict[str, Any]:
    """The body of a cell's worker process, up to the record it hands back.

    Ignores Ctrl-C (the parent's to handle: it kills the workers), sends the
    process's stdout and stderr to ``log_path`` (solver chatter and C-level
    crash output go there, not to the progress bar), arms a backstop that
    ends the process after ``backstop_s`` seconds (if the parent died,
    nobody enforces the watchdog), then solves. Every failure becomes a
    record; the caller sends it and ends the process with :func:`os._exit`
    (a thread a solver left behind must not keep the worker alive).
    """
    import faulthandler
    import signal

    t0 = time.monotonic()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    faulthandler.enable()
    faulthandler.dump_traceback_later(backstop_s, exit=True)
    rec = base_record(cell)
    try:
        run_cell(cell, workers=workers, deterministic=deterministic, record=rec)
    except BaseException as exc:  # every failure becomes a record; the sweep goes on
        rec.update(status="error", error=error_text(exc), wall_s=time.monotonic() - t0)
    return rec


def log_path_for(log_dir: Path, cell: Cell) -> str:
    """Where a cell's worker log goes in the driver's ``OUT/.cells/`` (kept only for failed cells)."""
    return str(log_dir / (hashlib.sha1(cell.key.encode()).hexdigest()[:16] + ".log"))


def watchdog_limit_s(cell: Cell, factor: float, grace: float) -> float:
    """Seconds a cell may run before the watchdog kills it: ``factor * time limit + grace``."""
    return factor * cell.time_limit_s + grace


def timeout_record(cell: Cell, elapsed: float, factor: float, grace: float) -> dict[str, Any]:
    """The record of a cell the watchdog killed."""
    rec = base_record(cell)
    rec.update(status="timeout", wall_s=elapsed,
               error=f"no result within the watchdog limit of {watchdog_limit_s(cell, factor, grace):g} s "
                     f"({factor:g} x time limit + {grace:g} s); killed")
    return rec


def failed_record(cell: Cell, exitcode: int | None, log_tail: str, elapsed: float) -> dict[str, Any]:
    """The record of a worker that ended without sending one (a signal, a nonzero exit)."""
    rec = base_record(cell)
    if exitcode is not None and exitcode < 0:
        why = f"worker killed by {signal_name(-exitcode)}"
    else:
        why = f"worker exited with code {exitcode}"
    rec.update(status="error", wall_s=elapsed, error=why + (f": {log_tail}" if log_tail else ""))
    return rec


def signal_name(code: int) -> str:
    import signal

    try:
        return signal.Signals(code).name
    except ValueError:
        return f"signal {code}"


def tail_of_log(text: str, max_chars: int = 600) -> str:
    """The last four non-empty lines of a worker's log (of a crash dump: its ``Fatal Python error`` line
    and the three innermost frames), joined by `` | ``, at most ``max_chars``.

    The harness's own part of a crash dump (:mod:`faulthandler`) is left out: the frames below
    :func:`cell_in_worker`, the thread's id and the list of extension modules. What is left names
    the cell's failure (``Fatal Python error: Segmentation fault | File ..., line 5 in solve | ...``),
    the same under either backend.
    """
    lines: list[str] = []
    harness = False
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("Extension modules:", "Current thread 0x", "Thread 0x")):
            continue
        is_frame = line.startswith('File "')
        if harness and is_frame:
            continue
        harness = is_frame and line.endswith(" in cell_in_worker")
        lines.append(line)
    keep = lines[-4:]
    fatal = [i for i, ln in enumerate(lines) if ln.startswith("Fatal Python error")]
    if fatal:  # a crash dump lists the innermost frame first: the cause and the frames nearest to it
        keep = lines[fatal[-1]:fatal[-1] + 4]
    return " | ".join(keep)[-max_chars:]


def read_log(path: str) -> str:
    """A worker's log, empty when it cannot be read."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            return fh.read()
    except OSError:
        return ""
