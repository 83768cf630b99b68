"""Solutions: the one constructor every solver ends through, and the file format.

:func:`build_solution` is where a solver's plan becomes a :class:`Solution`:
it calls the evaluator, checks the solver's claimed status against what the
evaluator finds, and raises :class:`~hybrid_sched.errors.SolverBugError` when
a solver labels a broken schedule ``optimal`` or ``feasible``.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from hybrid_sched import schema
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.errors import InputError, InvalidSolutionError, SolverBugError
from hybrid_sched.evaluator import Evaluation, Violation, evaluate, evaluate_executed
from hybrid_sched.timed import Execution, Stay, TaskTimes

Status = Literal["optimal", "feasible", "infeasible", "unknown"]
STATUSES: tuple[str, ...] = ("optimal", "feasible", "infeasible", "unknown")
EXIT_CODES = {"optimal": 0, "feasible": 0, "infeasible": 3, "unknown": 4}

TIMETABLE_TOLERANCE = 1e-6
"""Relative tolerance when a solution file's times are checked against the earliest timetable."""

OPTIMALITY_GAP = 1e-5
"""Largest relative gap ``(objective - bound) / max(1, |objective|)`` an ``optimal`` claim may carry
(spec section 5: optimal within the solver's stated gap of 0; CP-SAT's scaled model and HiGHS's
tolerances leave a few 1e-6). A solver with a wider gap reports ``feasible`` with that bound;
:func:`build_solution` refuses an ``optimal`` claim beyond it and ``evaluate`` a file with one."""

MAX_SEED = 2**53 - 1
"""Largest seed accepted: the solution file records it as a JSON integer, and JSON readers that
hold numbers as IEEE doubles (JavaScript, many others) keep integers exactly only up to 2**53."""

NO_PROOF = None
"""The status a solver passes to :func:`build_solution` for a plan without a proof: the evaluator
decides ``feasible`` (every hard constraint met, every task served) or ``unknown``."""


@dataclass(frozen=True)
class Solution:
    """A solver's result: the plan with its evaluation, status, bound and stats.

    ``evaluation`` is None only when no plan exists (``infeasible`` proven, or
    ``unknown`` with nothing found).
    """

    instance: str
    solver: str
    status: Status
    evaluation: Evaluation | None
    bound: float | None
    runtime_s: float
    seed: int
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def objective(self) -> float | None:
        return None if self.evaluation is None else self.evaluation.objective

    @property
    def routes(self):
        return None if self.evaluation is None else self.evaluation.routes

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.status]


EXECUTION_DEADLINE: contextvars.ContextVar[float | None] = contextvars.ContextVar("execution_deadline", default=None)
"""The deadline (``time.monotonic()``) of executions that :func:`build_solution` starts without one of its own.

``solvers.guard.solve_within`` sets it to the solve's deadline for the whole call (:func:`execution_deadline`),
so that a solver which builds its solutions without a ``deadline`` still runs the executor within the command's
time limit (a 200-AGV execution of the rule's orders ran 141 s past a 30 s limit without it)."""


@contextlib.contextmanager
def execution_deadline(deadline: float | None) -> Iterator[None]:
    """Within the block, :func:`build_solution` executes plans by ``deadline`` unless it is given one."""
    token = EXECUTION_DEADLINE.set(deadline)
    try:
        yield
    finally:
        EXECUTION_DEADLINE.reset(token)


def build_solution(
    ci: CompiledInstance,
    solver: str,
    routes: Sequence[Sequence[int]] | None,
    status: str | None,
    *,
    bound: float | None = None,
    runtime_s: float = 0.0,
    seed: int = 0,
    stats: dict[str, Any] | None = None,
    execution: Execution | None = None,
    deadline: float | None = None,
) -> Solution:
    """Evaluate a solver's plan and label it honestly: the one place that decides the status.

    A solver states only what it has proven (``optimal``, ``infeasible``) or
    :data:`NO_PROOF`; ``feasible`` versus ``unknown`` is decided here from the
    evaluator's verdict, never by the solver.

    Parameters
    ----------
    ci
        The compiled instance.
    solver
        Registry name of the solver.
    routes
        Task indices per AGV, or None when the solver has no plan.
    status
        What the solver claims: ``optimal`` (proven), ``infeasible``
        (proven), :data:`NO_PROOF` (None: ``feasible`` when the evaluator
        finds the plan valid, else ``unknown``), or, from older callers,
        ``feasible`` (checked) or ``unknown``.
    bound
        A proven lower bound on the optimal objective, or None. An
        ``optimal`` claim's bound must be within :data:`OPTIMALITY_GAP` of
        the objective (None: the objective itself).
    execution, deadline
        Only with ``constraints.conflicts: "avoid"`` (conflicts.md): the executed
        plan, or None to have :func:`hybrid_sched.execute.execute` make one from
        ``routes`` (by ``deadline``, a ``time.monotonic()`` value). The claim is
        checked against the earliest timetable (a solver's proof is about the
        conflict-free plan), the figures come from the execution: a claimed
        ``optimal`` stays so only when the executed objective is within the gap
        of the bound (else ``feasible`` with the bound); a conflict or a broken
        timed-path rule makes the plan ``unknown`` with its violations.

    Raises
    ------
    SolverBugError
        When the claim contradicts the evaluator: ``optimal``/``feasible``
        with a broken hard constraint or an unserved task, ``infeasible``
        with a valid plan, a bound above a valid plan's objective, or an
        ``optimal`` claim whose bound leaves a gap.
    """
    if status is not NO_PROOF and status not in STATUSES:
        raise ValueError(f"solver {solver!r}: unknown status {status!r}")
    stats = dict(stats or {})
    if routes is not None and ci.instance.constraints.conflicts == "avoid":
        if deadline is None:
            deadline = EXECUTION_DEADLINE.get()
        return _build_executed(ci, solver, routes, status, bound=bound, runtime_s=runtime_s, seed=seed,
                               stats=stats, execution=execution, deadline=deadline)
    if execution is not None:
        raise ValueError(f"solver {solver!r}: an execution was given but constraints.conflicts is 'off'")
    status, ev, bound = _checked_claim(ci, solver, routes, status, bound)
    return Solution(ci.instance.name, solver, status, ev, bound, float(runtime_s), int(seed), stats)  # type: ignore[arg-type]


def _checked_claim(ci: CompiledInstance, solver: str, routes: Sequence[Sequence[int]] | None, status: str | None,
                   bound: float | None) -> tuple[str, Evaluation | None, float | None]:
    """The status, earliest-timetable evaluation and bound of a solver's claim; raises on a contradiction."""
    ev = None if routes is None else evaluate(ci, routes)
    if status is NO_PROOF:
        status = "feasible" if ev is not None and ev.is_valid else "unknown"
    if status in ("optimal", "feasible"):
        if ev is None:
            raise SolverBugError(f"solver {solver!r} claimed {status!r} without a plan")
        if ev.violations:
            v = ev.violations[0]
            raise SolverBugError(
                f"solver {solver!r} claimed {status!r} but the evaluator finds a broken constraint: "
                f"{v.constraint} by {v.amount:g}" + (f" (task {v.task})" if v.task else "")
            )
    elif status == "infeasible":
        if ev is not None and ev.is_valid:
            raise SolverBugError(f"solver {solver!r} claimed 'infeasible' but returned a valid plan")
    if bound is not None:
        if not math.isfinite(bound):
            bound = None
        elif ev is not None and ev.is_valid and bound > ev.objective * (1 + 1e-9) + 1e-9:
            raise SolverBugError(f"solver {solver!r}: bound {bound} exceeds the objective {ev.objective} of its plan")
    if status == "optimal" and bound is None:
        bound = ev.objective  # type: ignore[union-attr]
    if status == "optimal" and not _within_gap(ev.objective, bound):  # type: ignore[union-attr]
        raise SolverBugError(f"solver {solver!r} claimed 'optimal' with bound {bound} below its objective "
                             f"{ev.objective} by more than the gap {OPTIMALITY_GAP:g}")  # type: ignore[union-attr]
    return status, ev, bound


def _build_executed(ci: CompiledInstance, solver: str, routes: Sequence[Sequence[int]], status: str | None, *,
                    bound: float | None, runtime_s: float, seed: int, stats: dict[str, Any],
                    execution: Execution | None, deadline: float | None) -> Solution:
    """:func:`build_solution` with ``conflicts: "avoid"``: the claim checked on the earliest timetable, executed."""
    claimed, _, bound = _checked_claim(ci, solver, routes, status, bound)
    given = execution is not None
    if execution is None:
        from hybrid_sched.execute import execute  # the executor loads only for conflict-aware instances

        execution = execute(ci, routes, deadline=deadline, seed=seed)
    ev = evaluate_executed(ci, routes, execution)
    if claimed == "infeasible":
        final = "infeasible"
    elif not ev.is_valid:
        if given and status == "feasible":
            v = ev.violations[0]
            raise SolverBugError(f"solver {solver!r} claimed 'feasible' for its execution but the evaluator finds "
                                 f"a broken constraint: {v.constraint}" + (f" ({v.detail})" if v.detail else ""))
        final = "unknown"
    elif claimed == "optimal" and _within_gap(ev.objective, bound):
        final = "optimal"
    elif claimed == "unknown":  # an older caller's explicit 'unknown' stands, as without conflicts
        final = "unknown"
    else:
        final = "feasible"
    if execution.stats:
        stats["execution"] = dict(execution.stats)
    return Solution(ci.instance.name, solver, final, ev, bound, float(runtime_s), int(seed), stats)  # type: ignore[arg-type]


def _within_gap(objective: float, bound: float | None) -> bool:
    """``bound`` proves ``objective`` optimal within :data:`OPTIMALITY_GAP` (from either side)."""
    return bound is not None and abs(objective - bound) <= OPTIMALITY_GAP * max(1.0, abs(objective))


def solution_to_dict(
    ci: CompiledInstance, sol: Solution, *, paths: bool = True, deadline: float | None = None
) -> dict[str, Any]:
    """The solution as a JSON document of spec section 5.

    Node paths (optional in the format) are computed with A*; when
    ``deadline`` (a ``time.monotonic()`` value) passes while they are being
    computed, every path is left out and ``stats.paths_omitted`` says why.
    An executed plan (``conflicts: "avoid"``) carries each AGV's
    ``timed_path`` instead of per-task paths (conflicts.md section 2 lets
    them be left out; an executed leg need not be a shortest path, which a
    per-task ``path`` must be).
    """
    import time

    omitted = None
    inst = ci.instance
    routes = []
    ev = sol.evaluation
    if ev is not None and ev.execution is not None:
        paths = False
    for a, agv in enumerate(inst.agvs):
        tasks = []
        if ev is not None:
            pos = agv.start
            for j in ev.routes[a]:
                t = inst.tasks[j]
                entry: dict[str, Any] = {
                    "task": t.id,
                    "pickup_start": float(ev.pickup_start[j]),
                    "pickup_end": float(ev.pickup_end[j]),
                    "delivery_start": float(ev.delivery_start[j]),
                    "completion": float(ev.completion[j]),
                }
                if paths:
                    if deadline is not None and time.monotonic() > deadline:
                        paths, omitted = False, "time limit reached while computing node paths"
                    else:
                        entry["path"] = ci.leg_path(pos, t.pickup, t.delivery)
                pos = t.delivery
                tasks.append(entry)
        route: dict[str, Any] = {"agv": agv.id, "tasks": tasks}
        if ev is not None and ev.execution is not None:
            route["timed_path"] = [[st.node, float(st.arrive), None if st.depart is None else float(st.depart)]
                                   for st in ev.execution.paths[a]]
        routes.append(route)
    if ev is None:
        unassigned = [t.id for t in inst.tasks]
    else:
        served = {j for r in ev.routes for j in r}
        unassigned = [t.id for j, t in enumerate(inst.tasks) if j not in served]
    if omitted:
        for r in routes:
            for entry in r["tasks"]:
                entry.pop("path", None)
    stats = _jsonable(sol.stats)
    if omitted:
        stats["paths_omitted"] = omitted
    return {
        "format": schema.SOLUTION_FORMAT,
        "instance": inst.name,
        "solver": sol.solver,
        "status": sol.status,
        "objective": sol.objective,
        "bound": sol.bound,
        "runtime_s": round(sol.runtime_s, 6),
        "seed": sol.seed,
        "routes": routes,
        "unassigned": unassigned,
        "metrics": None if ev is None else dict(ev.metrics),
        "violations": [] if ev is None else [v.to_dict() for v in ev.violations],
        "stats": stats,
    }


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if hasattr(x, "item"):
        return _jsonable(x.item())
    return x


@dataclass(frozen=True)
class SolutionCheck:
    """What :func:`check_solution` finds: the recomputed evaluation and every disagreement."""

    evaluation: Evaluation
    problems: tuple[str, ...]
    violations: tuple[Violation, ...]


def _close(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def consistent_check(ci: CompiledInstance, data: Any, source: str | None, purpose: str) -> SolutionCheck:
    """:func:`check_solution` of a solution document that must agree with the evaluator.

    Raises
    ------
    InputError
        Naming the first disagreement (and how many more), for the ``purpose``
        (``"plot"``, ``"view"``) that refuses an inconsistent solution.
    """
    check = check_solution(ci, data, source)
    if check.problems:
        more = f" (and {len(check.problems) - 1} more)" if len(check.problems) > 1 else ""
        raise InputError(f"{check.problems[0]}{more}; refusing to {purpose} an inconsistent solution", source)
    return check


def check_solution(ci: CompiledInstance, data: Any, source: str | None = None) -> SolutionCheck:
    """Check a solution document against an instance (``hybrid-sched evaluate``).

    The task orders are re-timed by the evaluator; every reported time,
    figure and violation is compared with the recomputation.

    Raises
    ------
    InvalidSolutionError
        When the document is malformed or names unknown AGVs or tasks.
    """
    if not isinstance(data, dict):
        raise InvalidSolutionError(f"(top level): expected a JSON object, got {type(data).__name__}", source)
    try:
        m = schema.SolutionModel.model_validate(data)
    except schema.ValidationError as exc:  # pydantic is imported only when one is raised
        raise InvalidSolutionError(schema.first_error_message(exc, data), source) from None
    if not 0 <= m.seed <= MAX_SEED:
        raise InvalidSolutionError(f"seed: must be from 0 to {MAX_SEED} (2**53 - 1), got {m.seed}", source)
    inst = ci.instance
    task_index = {t.id: i for i, t in enumerate(inst.tasks)}
    if m.instance != inst.name:
        raise InvalidSolutionError(f"instance: solution is for {m.instance!r}, not {inst.name!r}", source)
    if [r.agv for r in m.routes] != [a.id for a in inst.agvs]:
        raise InvalidSolutionError(
            "routes: must list every AGV of the instance once, in instance order "
            f"(got {[r.agv for r in m.routes]})", source)
    orders: list[list[int]] = []
    seen: dict[str, str] = {}
    for ri, r in enumerate(m.routes):
        order = []
        for ti, st in enumerate(r.tasks):
            if st.task not in task_index:
                raise InvalidSolutionError(f"routes[{ri}].tasks[{ti}].task: unknown task {st.task!r}", source)
            if st.task in seen:
                raise InvalidSolutionError(
                    f"routes[{ri}].tasks[{ti}].task: task {st.task!r} also served by {seen[st.task]!r}", source)
            seen[st.task] = r.agv
            order.append(task_index[st.task])
        orders.append(order)
    for ui, tid in enumerate(m.unassigned):
        if tid not in task_index:
            raise InvalidSolutionError(f"unassigned[{ui}]: unknown task {tid!r}", source)
        if tid in seen:
            raise InvalidSolutionError(f"unassigned[{ui}]: task {tid!r} is also served by {seen[tid]!r}", source)
    problems: list[str] = []
    extra: list[Violation] = []
    execution = _file_execution(ci, m, orders, task_index, problems, extra)
    ev = evaluate(ci, orders) if execution is None else evaluate_executed(ci, orders, execution)
    tol = TIMETABLE_TOLERANCE
    for ri, r in enumerate(m.routes):
        pos = inst.agvs[ri].start
        for ti, st in enumerate(r.tasks):
            j = task_index[st.task]
            t = inst.tasks[j]
            earliest = (("pickup_start", ev.pickup_start[j]), ("pickup_end", ev.pickup_end[j]),
                        ("delivery_start", ev.delivery_start[j]), ("completion", ev.completion[j]))
            # an executed plan's times are checked against its stays (ev.violations), not the earliest timetable
            for name, want in earliest if execution is None else ():
                got = getattr(st, name)
                if not _close(got, float(want), tol):
                    problems.append(
                        f"routes[{ri}].tasks[{ti}].{name}: {got:g} differs from the earliest timetable's {want:g}"
                    )
                    extra.append(Violation("timetable", abs(got - float(want)), task=st.task, agv=r.agv))
            if st.path is not None:
                why = _path_problem(ci, st.path, pos, t.pickup, t.delivery)
                if why:
                    problems.append(f"routes[{ri}].tasks[{ti}].path: {why}")
            pos = t.delivery
    served = {j for o in orders for j in o}
    missing = sorted(t.id for j, t in enumerate(inst.tasks) if j not in served and t.id not in set(m.unassigned))
    if missing:
        problems.append(f"unassigned: tasks {missing} are neither served nor listed as unassigned")
    if m.metrics is None:
        if served:
            problems.append("metrics: missing (null) although the solution has routes")
    else:
        for name in schema.METRIC_NAMES + (schema.CONFLICT_METRIC_NAMES if execution is not None else ()):
            got, want = getattr(m.metrics, name), ev.metrics[name]
            if not _close(got, want, tol):
                problems.append(f"metrics.{name}: reported {got} but the evaluator computes {want}")
        if inst.constraints.conflicts == "off":
            for name in schema.CONFLICT_METRIC_NAMES:
                if getattr(m.metrics, name) is not None:
                    problems.append(f"metrics.{name}: given, but constraints.conflicts is 'off' (no such metric)")
    if m.metrics is None and not served:
        # No schedule at all (``infeasible``, or ``unknown`` with nothing found): there is no
        # timetable whose objective or violations could be reported; solution_to_dict writes
        # null and [] for them.
        if m.objective is not None:
            problems.append(f"objective: reported {m.objective} although the solution has no schedule")
        if m.violations:
            problems.append("violations: listed although the solution has no schedule (metrics null)")
    else:
        if m.objective is None:
            problems.append("objective: missing (null) although the solution has a schedule")
        elif not _close(m.objective, ev.objective, tol):
            problems.append(f"objective: reported {m.objective} but the evaluator computes {ev.objective}")
        reported = sorted(_violation_key(v) for v in m.violations)
        actual = sorted(_violation_key(v) for v in ev.violations)
        if reported != actual:
            # each conflict or broken timed-path rule not reported comes first, named in full
            listed = set(reported)
            unreported = [f"conflict: {c.describe()}" for c in ev.conflicts
                          if _violation_key(Violation.of_conflict(c)) not in listed]
            unreported += [v.detail or "" for v in ev.violations
                           if v.constraint == "timed_path" and _violation_key(v) not in listed]
            problems[:0] = unreported
            short = lambda keys: sorted(k[:3] for k in keys)  # noqa: E731
            problems.append(f"violations: reported {short(reported)} but the evaluator finds {short(actual)}")
    if m.status in ("optimal", "feasible") and (ev.violations or extra):
        problems.append(f"status: {m.status!r} but the schedule breaks a hard constraint or leaves tasks unserved")
    if m.status == "infeasible" and ev.is_valid and not extra:
        problems.append("status: 'infeasible' but the solution holds a valid schedule")
    if m.bound is not None and ev.is_valid and m.bound > ev.objective * (1 + tol) + tol:
        problems.append(f"bound: {m.bound} is above the objective {ev.objective} of a valid schedule")
    if m.status == "optimal" and m.bound is None:
        problems.append("bound: missing (null) although status is 'optimal' (a proven optimum has a bound "
                        "equal to its objective)")
    elif m.status == "optimal" and not _within_gap(ev.objective, m.bound):
        problems.append(f"bound: {m.bound} differs from the objective {ev.objective} by more than the gap "
                        f"{OPTIMALITY_GAP:g} although status is 'optimal'")
    return SolutionCheck(ev, tuple(problems), tuple(ev.violations) + tuple(extra))


def _violation_key(v: Any) -> tuple:
    """What two violations must share to be the same: constraint, task, AGV and, for conflicts, kind, place, times."""
    key: tuple = (v.constraint, v.task or "", v.agv or "")
    if v.constraint == "conflict":
        times = tuple(tuple("inf" if x is None else f"{x:.9g}" for x in t) for t in v.times or ())
        key += (v.kind or "", tuple(v.agvs or ()), v.node or "", tuple(v.edge or ()), times)
    return key


def _file_execution(ci: CompiledInstance, m: Any, orders: list[list[int]], task_index: dict[str, int],
                    problems: list[str], extra: list[Violation]) -> Execution | None:
    """The execution a solution file states (its timed paths and task times), None when it states none.

    With ``conflicts: "avoid"`` every route of a schedule carries a ``timed_path``; one missing is a
    problem and a violation. With ``"off"`` a timed path is a problem (it would do nothing).
    """
    inst = ci.instance
    has_schedule = m.metrics is not None or any(orders)
    if inst.constraints.conflicts == "off" or not has_schedule:
        for ri, r in enumerate(m.routes):
            if r.timed_path is not None:
                why = ("constraints.conflicts is 'off'" if inst.constraints.conflicts == "off"
                       else "the solution has no schedule")
                problems.append(f"routes[{ri}] ({schema.display_id(r.agv)}).timed_path: given, but {why}")
        return None
    missing = [ri for ri, r in enumerate(m.routes) if r.timed_path is None]
    for ri in missing:
        agv = inst.agvs[ri].id
        problems.append(f"routes[{ri}] ({schema.display_id(agv)}).timed_path: missing; with constraints.conflicts "
                        "'avoid' every route carries its timed path (conflicts.md section 2)")
        extra.append(Violation("timed_path", 1.0, agv=agv, detail="timed_path missing"))
    if missing:
        return None
    paths = [[Stay(node, float(arrive), None if depart is None else float(depart))
              for node, arrive, depart in r.timed_path] for r in m.routes]
    times = {task_index[st.task]: TaskTimes(st.pickup_start, st.pickup_end, st.delivery_start, st.completion)
             for r in m.routes for st in r.tasks}
    return Execution(paths, times)


def _path_problem(ci: CompiledInstance, path: list[str], source: str, pickup: str, delivery: str) -> str | None:
    """Why a reported path is not a shortest empty + loaded leg, or None."""
    if not path or path[0] != source or path[-1] != delivery or pickup not in path:
        return f"must start at {source!r}, pass {pickup!r} and end at {delivery!r}"
    mp = ci.instance.map
    if mp.kind == "euclidean":
        return None if path == [source, pickup, delivery] else "on a euclidean map it must be [from, pickup, delivery]"
    length, bad = ci.map_graph.path_length(path)
    if bad is not None:
        return f"{bad[0]!r} -> {bad[1]!r} is not an edge of the map"
    key = ci.key_index
    best = ci.dist[key[source], key[pickup]] + ci.dist[key[pickup], key[delivery]]
    if length > best * (1 + 1e-9) + 1e-9:
        return f"length {length:g} is longer than the shortest {best:g}"
    return None
