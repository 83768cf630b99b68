"""The benchmark harness: ``hybrid-sched bench``.

A sweep is the grid *instance x solver x seed x time limit*. Every cell runs
in its own worker process (``multiprocessing`` forkserver, preloaded with the
domain modules so that a cell does not pay the interpreter start-up), at most
``jobs`` at a time, under a hard wall-clock watchdog of
``watchdog_factor * time_limit_s + watchdog_grace_s`` seconds after which the
parent kills it. The parent, and only the parent, appends one JSON line per
finished cell to ``OUT/results.jsonl`` (one ``write`` of a complete line,
then flush and fsync), so that a sweep killed at any moment loses at most the
cells that were running, and a rerun skips every cell already recorded.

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

Cell statuses: the solver's ``optimal | feasible | infeasible | unknown``;
``refused`` (the solver declined the instance, e.g. brute force above its size
cap: not a failure); ``error`` (an exception, a nonzero exit, a signal, or a
solution the checker rejects) and ``timeout`` (killed by the watchdog). Both
of the last two are failures: the sweep goes on and exits with code 1.

The summary (``summary.md``, ``summary.csv``, ``pairwise.csv``, per-instance
``instances.csv`` and PNG plots
under ``plots/``) is a pure function of ``results.jsonl`` and the optional
reference tables, regenerated at the end of a sweep and by
``hybrid-sched bench --summarize OUT``. It covers every record of the file,
so several invocations (e.g. brute force on the tiny suite only, the other
solvers on every suite) can share one ``OUT`` and one summary; each
invocation's command line is appended to ``OUT/commands.txt``. Definitions:

- *best known* of an instance: the smallest objective of a valid schedule
  (status ``optimal`` or ``feasible``) over every record of the results file
  and every reference table (``best_known``, ``optimal_objective``);
- *proven optimum*: a reference ``optimal_objective`` (or ``best_known``
  flagged ``optimal``), the objective of a record with status ``optimal``, or
  the best known value when some record's proven bound reaches it;
- *gap* of a cell: ``100 * (objective - ref) / |ref|`` (``|ref|`` replaced by
  1 when it is 0), over the cells with a valid schedule;
- ``completion_std``: the population standard deviation (``ddof=0``) of the
  per-task completion times of the schedule, a descriptive statistic of the
  paper's tables, not an objective term;
- pairwise comparisons use, per instance, the mean objective over the seeds
  with a valid schedule; instances where both solvers have one are counted as
  wins/losses/ties (relative tolerance 1e-9) and enter a paired Wilcoxon
  signed-rank test (``scipy.stats.wilcoxon``; ``n/a`` when every pair ties or
  fewer than two pairs differ).

Timing columns (``mean_runtime_s``, ``mean_wall_s``) are the only ones that
differ between an interrupted-then-resumed sweep and an uninterrupted one of
deterministic solvers.
"""

from __future__ import annotations

import time

_T0 = time.monotonic()

import csv  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from collections import defaultdict  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Iterable, Sequence  # noqa: E402

from hybrid_sched.errors import InputError  # noqa: E402
from hybrid_sched.references import Reference, read_reference_table  # noqa: E402

log = logging.getLogger(__name__)

RESULTS_FILE = "results.jsonl"
VALID_STATUSES = ("optimal", "feasible")
FAILED_STATUSES = ("error", "timeout")
TIMING_COLUMNS = ("mean_runtime_s", "mean_wall_s")
"""Summary columns that measure time and so differ between two runs of the same sweep."""
TIE_TOLERANCE = 1e-9
"""Relative difference below which two objectives tie."""
OUTPUT_RESERVE_S = 0.25
"""Seconds kept back from the time limit, as in ``hybrid-sched solve``."""
_PRELOAD = ["hybrid_sched.bench", "hybrid_sched.instance", "hybrid_sched.compiled",
            "hybrid_sched.evaluator", "hybrid_sched.solution", "scipy.sparse.csgraph", "networkx",
            "solvers", "solvers.rule", "solvers.brute"]
"""Modules the forkserver imports once, so that a cell does not pay for them (no solver that starts
threads or holds native state at import: those are imported by the cell itself)."""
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


def _base_record(cell: Cell) -> dict[str, Any]:
    return {"key": cell.key, "suite": cell.suite, "instance": cell.instance_file,
            "instance_file": cell.instance_file, "instance_path": cell.instance_path, "solver": cell.solver,
            "seed": cell.seed, "time_limit_s": cell.time_limit_s, "status": None, "objective": None,
            "bound": None, "runtime_s": None, "wall_s": None, "import_s": None, "metrics": None, "completion_std": None,
            "num_tasks": None, "num_agvs": None, "violations": [], "error": None, "host": host_info(),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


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

    rec = _base_record(cell) if record is None else record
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
        sol = solver.solve(ci, budget, seed=cell.seed)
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


def _error_text(exc: BaseException) -> str:
    import traceback

    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _cell_main(cell: Cell, conn, log_path: str, workers: int, deterministic: bool, backstop_s: float) -> None:
    """Body of a worker process: solve, send the record, exit."""
    import faulthandler
    import signal

    t0 = time.monotonic()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it kills the workers
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)  # solver chatter and C-level crash output go to the cell's log, not the progress bar
    os.dup2(fd, 2)
    os.close(fd)
    faulthandler.enable()
    # If the parent died (SIGKILL), nobody enforces the watchdog: the cell ends itself.
    faulthandler.dump_traceback_later(backstop_s, exit=True)
    rec = _base_record(cell)
    try:
        run_cell(cell, workers=workers, deterministic=deterministic, record=rec)
    except BaseException as exc:  # every failure becomes a record; the sweep goes on
        rec.update(status="error", error=_error_text(exc), wall_s=time.monotonic() - t0)
    conn.send(rec)
    conn.close()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # a thread a solver left behind must not keep the worker alive


# -- the results file ------------------------------------------------------------

def read_results(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Records of a results file, the last one per key, sorted by key.

    A line that is not a complete JSON object (a sweep killed in the middle
    of a write) is skipped with a warning.
    """
    by_key: dict[str, dict[str, Any]] = {}
    try:
        fh = open(path, encoding="utf-8")
    except FileNotFoundError:
        return []
    with fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                log.warning("%s:%d: skipping an incomplete line", path, n)
                continue
            if isinstance(rec, dict) and "key" in rec:
                by_key[rec["key"]] = rec
    return [by_key[k] for k in sorted(by_key)]


def append_record(path: str | os.PathLike, rec: dict[str, Any]) -> None:
    """Append one record as one complete line: one ``write``, flush, fsync."""
    line = json.dumps(rec, allow_nan=False, sort_keys=True) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        size = os.fstat(fd).st_size
        if size:
            with open(path, "rb") as fh:  # a line cut off by a kill must not swallow the next one
                fh.seek(size - 1)
                if fh.read(1) != b"\n":
                    line = "\n" + line
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)


# -- the sweep -------------------------------------------------------------------

@dataclass
class _Running:
    cell: Cell
    proc: Any
    conn: Any
    t_start: float
    log_path: str
    record: dict | None = None


def _signal_name(code: int) -> str:
    import signal

    try:
        return signal.Signals(code).name
    except ValueError:
        return f"signal {code}"


def _log_tail(path: str, max_chars: int = 600) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except OSError:
        return ""
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return " | ".join(lines[-4:])[-max_chars:]


def run_sweep(cells: Sequence[Cell], out_dir: str | os.PathLike, *, jobs: int = 1, workers: int = 1,
              deterministic: bool = False, watchdog_factor: float = 1.5, watchdog_grace_s: float = 10.0,
              retry_failed: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """Run the cells not yet in ``out_dir/results.jsonl``; return every record of the grid.

    Parameters
    ----------
    cells
        The grid (see :func:`build_grid`).
    out_dir
        Folder of ``results.jsonl`` (created if missing).
    jobs
        Worker processes at a time.
    watchdog_factor, watchdog_grace_s
        A cell still running ``watchdog_factor * time_limit_s + watchdog_grace_s``
        seconds after it started is killed and recorded as ``timeout``.
    retry_failed
        Also rerun the cells recorded as ``error`` or ``timeout`` (the new
        record supersedes the old one).

    Notes
    -----
    Workers come from a ``multiprocessing`` forkserver, which re-imports the
    parent's ``__main__`` module: call this from the CLI or a script file,
    not from code read on stdin.
    """
    import fcntl
    import multiprocessing as mp
    from multiprocessing.connection import wait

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
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        pending = list(reversed(todo))
        running: list[_Running] = []
        failures = 0
        bar = tqdm(total=len(todo), desc="bench", unit="cell", file=sys.stderr, disable=not progress,
                   mininterval=0.5, dynamic_ncols=True)
        try:
            while pending or running:
                while pending and len(running) < max(1, jobs):
                    cell = pending.pop()
                    limit = watchdog_factor * cell.time_limit_s + watchdog_grace_s
                    log_path = str(logs / (hashlib.sha1(cell.key.encode()).hexdigest()[:16] + ".log"))
                    recv, send = ctx.Pipe(duplex=False)
                    proc = ctx.Process(target=_cell_main, args=(cell, send, log_path, workers, deterministic,
                                                                limit + 5.0), daemon=False)
                    proc.start()
                    send.close()
                    running.append(_Running(cell, proc, recv, time.monotonic(), log_path))
                now = time.monotonic()
                next_kill = min(r.t_start + watchdog_factor * r.cell.time_limit_s + watchdog_grace_s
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
                    append_record(results, rec)
                    done[rec["key"]] = rec
                    if rec["status"] in FAILED_STATUSES:
                        failures += 1
                        log.warning("%s: %s: %s", rec["key"], rec["status"], rec["error"])
                    else:
                        try:
                            os.unlink(r.log_path)
                        except OSError:
                            pass
                    bar.update(1)
                    bar.set_postfix(failed=failures, refresh=False)
                running = still
        finally:
            bar.close()
            for r in running:  # interrupted: leave no worker behind
                r.proc.kill()
                r.proc.join(5)
        try:
            logs.rmdir()
        except OSError:
            pass
        return [done[c.key] for c in dict.fromkeys(cells)]
    finally:
        lock.close()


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
    limit = factor * r.cell.time_limit_s + grace
    elapsed = time.monotonic() - r.t_start
    if r.proc.is_alive():
        if elapsed < limit:
            return None
        r.proc.kill()
        r.proc.join(5)
        if r.record is not None:  # finished just in time, was exiting
            return _finish(r, elapsed)
        rec = _base_record(r.cell)
        rec.update(status="timeout", wall_s=elapsed,
                   error=f"no result within the watchdog limit of {limit:g} s "
                         f"({factor:g} x time limit + {grace:g} s); killed")
        return rec
    r.proc.join()
    _receive(r)
    if r.record is not None:
        return _finish(r, elapsed)
    rec = _base_record(r.cell)
    code = r.proc.exitcode
    if code is not None and code < 0:
        why = f"worker killed by {_signal_name(-code)}"
    else:
        why = f"worker exited with code {code}"
    tail = _log_tail(r.log_path)
    rec.update(status="error", wall_s=elapsed, error=why + (f": {tail}" if tail else ""))
    return rec


def _finish(r: _Running, elapsed: float) -> dict:
    rec = dict(r.record)  # type: ignore[arg-type]
    rec["wall_s"] = elapsed  # measured by the parent: worker start to exit
    return rec


# -- the summary -----------------------------------------------------------------

def read_reference(path: str) -> dict[str, Reference]:
    """A ``--reference`` table: :func:`hybrid_sched.references.read_reference_table` (the one reader)."""
    return read_reference_table(path)


def _merge_references(tables: Iterable[dict[str, Reference]]) -> dict[str, Reference]:
    merged: dict[str, Reference] = {}
    for table in tables:
        for name, ref in table.items():
            old = merged.get(name, Reference())
            best = min((v for v in (old.best_known, ref.best_known) if v is not None), default=None)
            merged[name] = Reference(best, old.optimal if old.optimal is not None else ref.optimal)
    return merged


def _gap(obj: float, ref: float) -> float:
    return 100.0 * (obj - ref) / (abs(ref) if ref != 0 else 1.0)


def _mean(values: Sequence[float]) -> float | None:
    vals = [v for v in values if v is not None]
    return math.fsum(vals) / len(vals) if vals else None


def instance_references(records: Sequence[dict], reference: dict[str, Reference] | None = None
                        ) -> dict[tuple[str, str], Reference]:
    """Best known value and proven optimum per (suite, instance name), from the records and the reference.

    Reference rows match an instance by its name or its file name (without ``.json``).
    """
    reference = reference or {}
    refs: dict[tuple[str, str], Reference] = {}
    by_inst: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        by_inst[(r["suite"], r["instance"])].append(r)
    for (suite, name), recs in by_inst.items():
        ref = reference.get(name) or reference.get(recs[0].get("instance_file", "")) or Reference()
        vals = [r["objective"] for r in recs if r["status"] in VALID_STATUSES and r["objective"] is not None]
        best = min(vals + ([ref.best_known] if ref.best_known is not None else []), default=None)
        opt = ref.optimal
        if opt is None:
            proved = [r["objective"] for r in recs if r["status"] == "optimal" and r["objective"] is not None]
            if proved:
                opt = min(proved)
            elif best is not None:
                bounds = [r["bound"] for r in recs if r.get("bound") is not None]
                if bounds and max(bounds) >= best - TIE_TOLERANCE * max(1.0, abs(best)):
                    opt = best
        if opt is not None and best is not None and best < opt - 1e-6 * max(1.0, abs(opt)):
            log.warning("%s/%s: a schedule of objective %g beats the stated optimum %g", suite, name, best, opt)
        refs[(suite, name)] = Reference(best, opt)
    return refs


SUMMARY_COLUMNS = (
    "suite", "time_limit_s", "solver", "cells", "instances", "with_schedule", "optimal", "feasible",
    "infeasible", "unknown", "refused", "failed", "solved_share", "mean_objective", "mean_gap_best_pct",
    "mean_gap_opt_pct", "gap_opt_cells", "makespan", "mean_completion", "completion_std", "mean_tardiness",
    "tardiness_penalty", "penalty", "throughput_per_hour", "distance", "balance_ratio",
    "mean_runtime_s", "mean_wall_s",
)
PAIR_COLUMNS = ("suite", "time_limit_s", "solver_a", "solver_b", "pairs", "wins_a", "losses_a", "ties",
                "only_a", "only_b", "wilcoxon_p")
INSTANCE_COLUMNS = ("suite", "time_limit_s", "solver", "instance", "cells", "statuses", "mean_objective",
                    "best_known", "optimum", "gap_best_pct", "gap_opt_pct", "mean_runtime_s")
_FIGURES = ("makespan", "mean_completion", "mean_tardiness", "tardiness_penalty", "penalty",
            "throughput_per_hour", "distance", "balance_ratio")


def _instance_means(records: Sequence[dict]) -> dict[tuple, dict[str, float]]:
    """(suite, T, solver) -> instance -> mean objective over the seeds with a valid schedule."""
    acc: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r["status"] in VALID_STATUSES and r["objective"] is not None:
            acc[(r["suite"], float(r["time_limit_s"]), r["solver"])][r["instance"]].append(r["objective"])
    return {k: {i: math.fsum(v) / len(v) for i, v in d.items()} for k, d in acc.items()}


def _wilcoxon(a: Sequence[float], b: Sequence[float]) -> float | None:
    import numpy as np

    d = np.asarray(a, float) - np.asarray(b, float)
    scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
    d[np.abs(d) <= TIE_TOLERANCE * scale] = 0.0
    if np.count_nonzero(d) < 2:
        return None
    from scipy.stats import wilcoxon

    try:
        p = float(wilcoxon(d, zero_method="wilcox").pvalue)
    except ValueError:
        return None
    return p if math.isfinite(p) else None


def summarize(records: Sequence[dict], reference: dict[str, Reference] | None = None) -> dict[str, Any]:
    """The summary of a sweep: rows per (suite, time limit, solver), pairwise rows, failures.

    A pure function of the records (and the reference table): the order of
    the records does not matter.
    """
    records = sorted(records, key=lambda r: r["key"])
    refs = instance_references(records, reference)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["suite"], float(r["time_limit_s"]), r["solver"])].append(r)
    rows = []
    for (suite, t, solver), recs in sorted(groups.items()):
        valid = [r for r in recs if r["status"] in VALID_STATUSES and r["objective"] is not None]
        count = {s: sum(r["status"] == s for r in recs) for s in ("optimal", "feasible", "infeasible", "unknown",
                                                                    "refused")}
        ref_of = {r["key"]: refs[(r["suite"], r["instance"])] for r in valid}
        gaps_best = [_gap(r["objective"], ref_of[r["key"]].best_known) for r in valid
                     if ref_of[r["key"]].best_known is not None]
        gaps_opt = [_gap(r["objective"], ref_of[r["key"]].optimal) for r in valid
                    if ref_of[r["key"]].optimal is not None]
        row: dict[str, Any] = {
            "suite": suite, "time_limit_s": t, "solver": solver, "cells": len(recs),
            "instances": len({r["instance_file"] for r in recs}), "with_schedule": len(valid), **count,
            "failed": sum(r["status"] in FAILED_STATUSES for r in recs),
            "solved_share": (count["optimal"] + count["infeasible"]) / len(recs),
            "mean_objective": _mean([r["objective"] for r in valid]),
            "mean_gap_best_pct": _mean(gaps_best), "mean_gap_opt_pct": _mean(gaps_opt),
            "gap_opt_cells": len(gaps_opt),
            "completion_std": _mean([r.get("completion_std") for r in valid]),
            "mean_runtime_s": _mean([r.get("runtime_s") for r in recs]),
            "mean_wall_s": _mean([r.get("wall_s") for r in recs]),
        }
        for f in _FIGURES:
            row[f] = _mean([(r.get("metrics") or {}).get(f) for r in valid])
        rows.append(row)
    means = _instance_means(records)
    pairs = []
    for suite, t in sorted({(s, t) for s, t, _ in groups}):
        names = sorted({sv for s, tt, sv in groups if s == suite and tt == t})
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                ma, mb = means.get((suite, t, a), {}), means.get((suite, t, b), {})
                common = sorted(set(ma) & set(mb))
                xa, xb = [ma[k] for k in common], [mb[k] for k in common]
                wins = sum(x < y - TIE_TOLERANCE * max(1.0, abs(x), abs(y)) for x, y in zip(xa, xb))
                losses = sum(y < x - TIE_TOLERANCE * max(1.0, abs(x), abs(y)) for x, y in zip(xa, xb))
                pairs.append({"suite": suite, "time_limit_s": t, "solver_a": a, "solver_b": b,
                              "pairs": len(common), "wins_a": wins, "losses_a": losses,
                              "ties": len(common) - wins - losses, "only_a": len(set(ma) - set(mb)),
                              "only_b": len(set(mb) - set(ma)), "wilcoxon_p": _wilcoxon(xa, xb)})
    failures = [{"key": r["key"], "status": r["status"], "error": r.get("error")}
                for r in records if r["status"] in FAILED_STATUSES]
    per_instance = []
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        cells[(r["suite"], float(r["time_limit_s"]), r["solver"], r["instance"])].append(r)
    for (suite, t, solver, inst), recs in sorted(cells.items()):
        ref = refs[(suite, inst)]
        mean = means.get((suite, t, solver), {}).get(inst)
        per_instance.append({
            "suite": suite, "time_limit_s": t, "solver": solver, "instance": inst, "cells": len(recs),
            "statuses": " ".join(sorted(r["status"] for r in recs)), "mean_objective": mean,
            "best_known": ref.best_known, "optimum": ref.optimal,
            "gap_best_pct": None if mean is None or ref.best_known is None else _gap(mean, ref.best_known),
            "gap_opt_pct": None if mean is None or ref.optimal is None else _gap(mean, ref.optimal),
            "mean_runtime_s": _mean([r.get("runtime_s") for r in recs]),
        })
    return {"rows": rows, "pairs": pairs, "failures": failures, "references": refs, "means": means,
            "instances": per_instance}


def _fmt(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow(["" if row[c] is None else (repr(row[c]) if isinstance(row[c], float) else row[c])
                        for c in columns])
    os.replace(tmp, path)


def _markdown(summary: dict[str, Any], source: str) -> str:
    lines = [f"# Benchmark summary of `{source}`", "",
             "Generated by `hybrid-sched bench --summarize`; definitions in `hybrid_sched/bench.py`. "
             "Objective figures are means over the cells with a valid schedule; gaps are in percent.", ""]
    key = SUMMARY_COLUMNS[:3]
    split = SUMMARY_COLUMNS.index("makespan")
    for heading, cols in (("Results and gaps", SUMMARY_COLUMNS[:split] + TIMING_COLUMNS),
                          ("The paper's figures (means over the cells with a valid schedule)",
                           key + tuple(c for c in SUMMARY_COLUMNS[split:] if c not in TIMING_COLUMNS))):
        lines += [f"## {heading}", ""]
        lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in summary["rows"]]
        lines.append("")
    lines += ["## Pairwise comparisons (per instance, mean objective over seeds)", ""]
    if summary["pairs"]:
        lines += ["| " + " | ".join(PAIR_COLUMNS) + " |", "|" + "---|" * len(PAIR_COLUMNS)]
        lines += ["| " + " | ".join(_fmt(p[c]) for c in PAIR_COLUMNS) + " |" for p in summary["pairs"]]
    else:
        lines.append("(fewer than two solvers)")
    lines += ["", "## Failed cells", ""]
    if summary["failures"]:
        lines += [f"- `{f['key']}`: {f['status']}: {f['error']}" for f in summary["failures"]]
    else:
        lines.append("none")
    return "\n".join(lines) + "\n"


def write_summary(out_dir: str | os.PathLike, reference: dict[str, Reference] | None = None, *,
                  plots: bool = True) -> dict[str, Any]:
    """Regenerate ``summary.md``, ``summary.csv``, ``pairwise.csv`` and the plots from ``results.jsonl``.

    Raises
    ------
    InputError
        When the folder holds no results file.
    """
    out = Path(out_dir)
    results = out / RESULTS_FILE
    if not results.is_file():
        raise InputError(f"--summarize: no {RESULTS_FILE} in this folder", str(out))
    records = read_results(results)
    summary = summarize(records, reference)
    _write_csv(out / "summary.csv", SUMMARY_COLUMNS, summary["rows"])
    _write_csv(out / "pairwise.csv", PAIR_COLUMNS, summary["pairs"])
    _write_csv(out / "instances.csv", INSTANCE_COLUMNS, summary["instances"])
    tmp = out / "summary.md.tmp"
    tmp.write_text(_markdown(summary, str(results)), encoding="utf-8")
    os.replace(tmp, out / "summary.md")
    if plots and summary["rows"]:
        from hybrid_sched.plot import plot_gap_vs_time, plot_performance_profile

        pdir = out / "plots"
        pdir.mkdir(exist_ok=True)
        for suite in sorted({r["suite"] for r in summary["rows"]}):
            plot_gap_vs_time([r for r in summary["rows"] if r["suite"] == suite], pdir / f"gap_vs_time_{suite}.png",
                             title=f"{suite}: mean gap to best known against time budget")
            for t in sorted({r["time_limit_s"] for r in summary["rows"] if r["suite"] == suite}):
                per_solver = {sv: m for (s, tt, sv), m in summary["means"].items() if s == suite and tt == t}
                solvers = sorted({r["solver"] for r in summary["rows"] if r["suite"] == suite
                                  and r["time_limit_s"] == t})
                instances = sorted({r["instance"] for r in records
                                    if r["suite"] == suite and float(r["time_limit_s"]) == t})
                plot_performance_profile({sv: per_solver.get(sv, {}) for sv in solvers}, instances,
                                         pdir / f"profile_{suite}_T{t:g}.png",
                                         title=f"{suite}, time limit {t:g} s: performance profile")
    return summary


# -- command line ------------------------------------------------------------------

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
    reference = _merge_references(read_reference(f) for f in args.reference)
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
                        retry_failed=args.retry_failed, progress=not args.no_progress)
    write_summary(args.out, reference, plots=not args.no_plots)
    failed = [r for r in records if r["status"] in FAILED_STATUSES]
    print(f"{args.out}: {len(records)} cells, {len(failed)} failed; summary in "
          f"{os.path.join(args.out, 'summary.md')}", file=sys.stderr)
    for r in failed[:5]:
        print(f"  {r['key']}: {r['status']}: {r['error']}", file=sys.stderr)
    return 1 if failed else 0
