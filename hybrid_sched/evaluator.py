"""The one evaluator: timetable, every figure, penalties, hard violations.

This is the only code that computes timing, tardiness, penalties and the
objective (spec sections 3 and 4). Solvers, the GA fitness, the RL reward,
the repair objective, the CLI and the tests all call :func:`evaluate` (or its
batched twin :func:`hybrid_sched.batch_eval.batch_evaluate`, held equal to it
by a test).

A plan is given as task orders: ``routes[a]`` is the tuple of task indices
that AGV ``a`` serves, in order. Tasks in no route are unserved. The
timetable is the earliest one for those orders (spec section 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hybrid_sched.compiled import CompiledInstance

if TYPE_CHECKING:
    from hybrid_sched.timed import Conflict, Execution

Routes = tuple[tuple[int, ...], ...]

HARD_TOLERANCE = 1e-9
"""Relative tolerance before a hard constraint counts as broken (float noise)."""


@dataclass(frozen=True)
class Violation:
    """A broken hard constraint (or an unserved task): which, how much, where.

    ``constraint`` is ``balance`` (amount ``T_max - zeta * T_avg``),
    ``deadline`` (amount: the task's tardiness), ``assignment`` (amount 1 per
    unserved task), ``timetable`` (a reported time differs from the earliest
    timetable; amount: the difference), ``conflict`` (conflicts.md section 3,
    amount 1 per conflict: ``kind``, both AGVs in ``agvs``, the ``node`` or
    ``edge`` and each AGV's interval in ``times``; ``agv`` is the first AGV) or
    ``timed_path`` (a rule of conflicts.md section 2 broken, amount 1, said in
    ``detail``).
    """

    constraint: str
    amount: float
    task: str | None = None
    agv: str | None = None
    kind: str | None = None
    agvs: tuple[str, str] | None = None
    node: str | None = None
    edge: tuple[str, str] | None = None
    times: tuple[tuple[float, float | None], tuple[float, float | None]] | None = None
    detail: str | None = None

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"constraint": self.constraint, "amount": self.amount, "task": self.task,
                               "agv": self.agv}
        if self.constraint == "conflict":
            out.update(kind=self.kind, agvs=list(self.agvs or ()), node=self.node,
                       edge=None if self.edge is None else list(self.edge),
                       times=[list(t) for t in self.times or ()])
        elif self.constraint == "timed_path":
            out["detail"] = self.detail
        return out

    @classmethod
    def of_conflict(cls, c: Conflict) -> Violation:
        """The violation of constraint ``conflict`` that reports ``c``."""
        return cls("conflict", 1.0, agv=c.agvs[0], kind=c.kind, agvs=c.agvs, node=c.node, edge=c.edge,
                   times=c.times)


@dataclass(frozen=True)
class Evaluation:
    """Everything the evaluator computes for one plan.

    Attributes
    ----------
    routes
        The plan, normalised to a tuple of tuples of task indices.
    pickup_start, pickup_end, delivery_start, completion
        Per task (NaN for unserved tasks).
    agv_finish
        ``T_a`` per AGV (with the return leg when ``return_to_start``).
    agv_distance
        Length travelled per AGV.
    metrics
        The figures of spec section 4, by name (section 5's ``metrics``).
    tardiness
        Per task (0 for unserved tasks or tasks without a due time).
    violations
        Broken hard constraints and unserved tasks (with ``conflicts: "avoid"`` also
        conflicts and broken timed-path rules).
    execution
        The execution the figures come from (:func:`evaluate_executed`), None for the
        earliest timetable (:func:`evaluate`).
    conflicts
        The conflicts of ``execution`` (conflicts.md section 3).
    """

    routes: Routes
    pickup_start: np.ndarray
    pickup_end: np.ndarray
    delivery_start: np.ndarray
    completion: np.ndarray
    agv_finish: np.ndarray
    agv_distance: np.ndarray
    tardiness: np.ndarray
    metrics: dict[str, float | None]
    violations: tuple[Violation, ...]
    execution: Execution | None = None
    conflicts: tuple[Conflict, ...] = ()

    @property
    def objective(self) -> float:
        return float(self.metrics["objective"])  # type: ignore[arg-type]

    @property
    def num_unserved(self) -> int:
        return int(np.isnan(self.completion).sum())

    @property
    def is_valid(self) -> bool:
        """Every task served and no hard constraint broken."""
        return not self.violations


# -- the terms of spec section 4, one definition each ---------------------------------
# Plain functions of numbers or numpy arrays, so that evaluate(), its batched twin
# (hybrid_sched.batch_eval) and the RL environment's partial-plan rewards share them.


def tardiness(completion, due):
    """``max(0, C_j - d_j)`` per task; 0 where there is no due time (inf) or the task is unserved (NaN)."""
    completion = np.asarray(completion, dtype=float)
    due = np.asarray(due, dtype=float)
    has = np.isfinite(due) & ~np.isnan(completion)
    return np.where(has, np.maximum(0.0, np.where(has, completion, 0.0) - np.where(has, due, 0.0)), 0.0)


def balance_gap(t_max, t_avg, zeta):
    """``g = T_max - zeta * T_avg``: priced as ``max(0, g)^a`` when balance is soft, broken when hard and > 0."""
    return t_max - zeta * t_avg


def range_overrun(agv_distance, max_distance):
    """``max(0, L_a - max_distance_a)`` per AGV (priced as ``overrun^a``)."""
    return np.maximum(0.0, np.asarray(agv_distance, dtype=float) - max_distance)


def unserved_term(num_unserved, b: float) -> float:
    """The equality term ``|h|^b`` of the unserved tasks (``h`` = their count) in the penalty degree P."""
    return float(num_unserved) ** b if num_unserved else 0.0


def partial_objective(ci: CompiledInstance, ev: Evaluation) -> float:
    """The objective of ``ev`` without the unserved-task term: the F of a partial plan (RL rewards)."""
    con = ci.instance.constraints
    return ev.objective - con.mu * unserved_term(ev.num_unserved, con.b)


def _check_routes(ci: CompiledInstance, routes: Sequence[Sequence[int]]) -> Routes:
    if len(routes) != ci.num_agvs:
        raise ValueError(f"routes has {len(routes)} entries, expected one per AGV ({ci.num_agvs})")
    n = ci.num_tasks
    out = []
    count = 0
    for r in routes:
        rr = tuple(map(int, r))
        count += len(rr)
        out.append(rr)
    flat = [t for rr in out for t in rr]
    if len(set(flat)) != count or (flat and (min(flat) < 0 or max(flat) >= n)):
        seen: set[int] = set()
        for a, rr in enumerate(out):
            for t in rr:
                if not 0 <= t < n:
                    raise ValueError(f"routes[{a}]: task index {t} out of range")
                if t in seen:
                    raise ValueError(f"routes[{a}]: task {ci.instance.tasks[t].id!r} appears twice")
                seen.add(t)
    return tuple(out)


def serve(
    ci: CompiledInstance, agv: int, t_free: float, pos: int, task: int
) -> tuple[float, float, float, float, float]:
    """Earliest timing of one task by one AGV (spec section 3).

    Parameters
    ----------
    agv, task
        Indices of the AGV and the task.
    t_free, pos
        When the AGV is free and at which key node it stands.

    Returns
    -------
    tuple
        ``(pickup_start, pickup_end, delivery_start, completion, distance)``,
        distance being the empty plus the loaded leg.
    """
    f = ci.fast
    speed = f.speed[agv]
    p, d = f.pickup[task], f.delivery[task]
    empty = f.dist[pos][p]
    loaded = f.dist[p][d]
    arrive = t_free + empty / speed
    release = f.release[task]
    start = arrive if arrive > release else release
    pickup_end = start + f.pickup_service[task]
    delivery_start = pickup_end + loaded / speed
    completion = delivery_start + f.delivery_service[task]
    return start, pickup_end, delivery_start, completion, empty + loaded


def evaluate(ci: CompiledInstance, routes: Sequence[Sequence[int]]) -> Evaluation:
    """Time a plan and compute every figure of spec section 4.

    Parameters
    ----------
    ci
        The compiled instance.
    routes
        ``routes[a]``: task indices of AGV ``a`` in service order.

    Returns
    -------
    Evaluation
    """
    plan = _check_routes(ci, routes)
    inst = ci.instance
    con = inst.constraints
    n, m = ci.num_tasks, ci.num_agvs

    nan = math.nan
    ps = [nan] * n
    pe = [nan] * n
    ds = [nan] * n
    cp = [nan] * n
    finish = [0.0] * m
    agv_dist = [0.0] * m
    delivery = ci.delivery.tolist()
    for a, route in enumerate(plan):
        t = inst.agvs[a].available_at
        pos = int(ci.agv_start[a])
        travelled = 0.0
        for j in route:
            ps[j], pe[j], ds[j], cp[j], leg = serve(ci, a, t, pos, j)
            t = cp[j]
            pos = delivery[j]
            travelled += leg
        if route and con.return_to_start:
            back = ci.fast.dist[pos][int(ci.agv_start[a])]
            travelled += back
            t += back / inst.agvs[a].speed
        finish[a] = t
        agv_dist[a] = travelled

    return _figures(ci, plan, ps, pe, ds, cp, finish, agv_dist)


def _figures(ci: CompiledInstance, plan: Routes, ps: list, pe: list, ds: list, cp: list, finish: list,
             agv_dist: list, earliest: Evaluation | None = None) -> Evaluation:
    """Every figure of spec section 4 from the task times, ``T_a`` and the distance per AGV.

    With ``earliest`` (an executed plan, conflicts.md section 4) the balance terms
    (``balance_ratio``, the soft balance term of P, hard balance) are those of the
    earliest timetable of the same orders; without it they come from ``finish``.
    """
    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n, m = ci.num_tasks, ci.num_agvs
    completion = np.array(cp)
    served = ~np.isnan(completion)
    num_served = int(served.sum())
    t_max = max(finish)
    t_sum = sum(finish)
    t_avg = t_sum / m
    # T_max / T_avg, as T_max * m / sum(T_a): T_avg itself can underflow to 0 for subnormal times.
    balance_ratio = t_max * m / t_sum if t_sum > 0 else 1.0
    bal_max, bal_avg = t_max, t_avg
    if earliest is not None:  # the balance of how the work is split, never of the waiting
        balance_ratio = earliest.metrics["balance_ratio"]
        bal_max = float(earliest.metrics["makespan"])  # type: ignore[arg-type]
        bal_avg = float(earliest.metrics["mean_agv_completion"])  # type: ignore[arg-type]
    mean_completion = float(completion[served].mean()) if num_served else 0.0

    due = ci.due
    tard = tardiness(completion, due)
    mean_tardiness = float(tard.mean())
    if con.deadlines == "off":
        tardiness_penalty = 0.0
    else:
        tardiness_penalty = float(
            sum(obj.alpha * w * x**obj.k for w, x in zip(ci.weight.tolist(), tard.tolist()) if x > 0)
        )
    distance = float(sum(agv_dist))

    # Penalty degree P (spec section 4): inequalities max(0, g)^a, equalities |h|^b.
    penalty = 0.0
    g_balance = balance_gap(bal_max, bal_avg, con.zeta)
    if con.balance == "soft" and g_balance > 0:
        penalty += g_balance**con.a
    for a in range(m):
        over = agv_dist[a] - ci.max_distance[a]
        if over > 0:
            penalty += over**con.a
    unserved = n - num_served
    if unserved:
        penalty += unserved_term(unserved, con.b)

    objective = (
        obj.makespan * t_max
        + obj.mean_completion * mean_completion
        + obj.distance * distance
        + tardiness_penalty
        + con.mu * penalty
    )
    # Tasks per hour of makespan; null when T_max is 0 (or so close to 0, e.g.
    # a subnormal available_at, that the rate is not a finite float). Divided by
    # T_max in seconds, not hours: T_max / 3600 underflows to 0 for a subnormal
    # T_max, which would turn 0 tasks per hour into null.
    seconds = t_max * ci.seconds_per_time_unit
    throughput = num_served * 3600.0 / seconds if seconds > 0 else None
    if throughput is not None and not math.isfinite(throughput):
        throughput = None

    violations: list[Violation] = []
    if con.balance == "hard" and g_balance > HARD_TOLERANCE * max(1.0, bal_max):
        violations.append(Violation("balance", float(g_balance)))
    if con.deadlines == "hard":
        for j in range(n):
            if tard[j] > HARD_TOLERANCE * max(1.0, float(due[j])):
                violations.append(Violation("deadline", float(tard[j]), task=inst.tasks[j].id))
    for j in np.flatnonzero(~served).tolist():
        violations.append(Violation("assignment", 1.0, task=inst.tasks[j].id))

    metrics = {
        "makespan": float(t_max),
        "mean_agv_completion": float(t_avg),
        "balance_ratio": float(balance_ratio),
        "mean_completion": mean_completion,
        "mean_tardiness": mean_tardiness,
        "tardiness_penalty": tardiness_penalty,
        "distance": distance,
        "penalty": float(penalty),
        "objective": float(objective),
        "throughput_per_hour": throughput,
    }
    ro = lambda x: np.array(x, dtype=float)  # noqa: E731
    arrays = [ro(ps), ro(pe), ro(ds), completion, ro(finish), ro(agv_dist), tard]
    for arr in arrays:
        arr.setflags(write=False)
    return Evaluation(plan, *arrays, metrics=metrics, violations=tuple(violations))


def evaluate_executed(ci: CompiledInstance, routes: Sequence[Sequence[int]], execution: Execution) -> Evaluation:
    """Every figure of an executed plan (conflicts.md section 4), its conflicts and broken timed-path rules.

    Task times come from ``execution.task_times``, the distance from every edge
    run of the timed paths (parking moves included), ``T_a`` from the executed
    times (the completion of the AGV's last task; with ``return_to_start`` the
    arrival of its last stay, where it parks at its start; ``available_at`` for
    an AGV without tasks), and the balance from the earliest timetable of the
    same orders (:func:`evaluate`). Two more metrics: ``conflicts`` and
    ``execution_delay`` (the executed minus the earliest completions, summed).

    Parameters
    ----------
    ci
        The compiled instance (a graph or grid map).
    routes
        ``routes[a]``: task indices of AGV ``a`` in service order.
    execution
        The timed paths and executed task times (:mod:`hybrid_sched.timed`).

    Returns
    -------
    Evaluation
        With ``execution`` and ``conflicts`` set; a conflict is a violation of
        constraint ``conflict``, a broken rule of section 2 one of ``timed_path``.
    """
    from hybrid_sched.timed import find_conflicts, path_problems_by_agv

    earliest = evaluate(ci, routes)
    plan = earliest.routes
    inst = ci.instance
    n, m = ci.num_tasks, ci.num_agvs
    nan = math.nan
    ps, pe, ds, cp = [nan] * n, [nan] * n, [nan] * n, [nan] * n
    for j in (j for r in plan for j in r):
        tt = execution.task_times.get(j)
        if tt is None:  # a broken rule (reported below); the figures keep the earliest times
            ps[j], pe[j], ds[j], cp[j] = (float(x[j]) for x in (earliest.pickup_start, earliest.pickup_end,
                                                                 earliest.delivery_start, earliest.completion))
        else:
            ps[j], pe[j], ds[j], cp[j] = tt.pickup_start, tt.pickup_end, tt.delivery_start, tt.completion
    finish = [0.0] * m
    agv_dist = [0.0] * m
    paths = execution.paths
    lanes: dict = {}  # lane lengths looked up once per node pair
    for a, route in enumerate(plan):
        agv = inst.agvs[a]
        path = paths[a] if a < len(paths) else []
        agv_dist[a] = _path_distance(ci, agv.speed, path, lanes)
        if not route:
            finish[a] = agv.available_at
        elif inst.constraints.return_to_start and path:
            finish[a] = max(float(path[-1].arrive), cp[route[-1]])
        else:
            finish[a] = cp[route[-1]]
    ev = _figures(ci, plan, ps, pe, ds, cp, finish, agv_dist, earliest)
    conflicts = tuple(find_conflicts(ci, paths)) if len(paths) == m else ()
    problems = path_problems_by_agv(ci, plan, execution)
    violations = list(ev.violations)
    violations += [Violation.of_conflict(c) for c in conflicts]
    violations += [Violation("timed_path", 1.0, agv=inst.agvs[a].id if a is not None else None, detail=msg)
                   for a, msg in problems]
    served = ~np.isnan(ev.completion)
    delay = float(np.sum(ev.completion[served] - earliest.completion[served]))
    metrics = dict(ev.metrics)
    metrics["conflicts"] = len(conflicts)
    metrics["execution_delay"] = delay
    return Evaluation(plan, ev.pickup_start, ev.pickup_end, ev.delivery_start, ev.completion, ev.agv_finish,
                      ev.agv_distance, ev.tardiness, metrics, tuple(violations), execution, conflicts)


def _path_distance(ci: CompiledInstance, speed: float, path, lanes: dict) -> float:
    """Length of every edge run of a timed path (of parallel edges, the one whose time fits)."""
    total = 0.0
    for s, nxt in zip(path, path[1:]):
        if s.depart is None or s.node == nxt.node:
            continue
        pair = (s.node, nxt.node)
        lengths = lanes.get(pair)
        if lengths is None:
            lengths = lanes[pair] = ci.lane_lengths(*pair)
        if len(lengths) == 1:
            total += lengths[0]
        elif lengths:
            run = (nxt.arrive - s.depart) * speed
            total += min(lengths, key=lambda x: abs(x - run))
    return total


# -- how plans rank ---------------------------------------------------------------------
PLAN_RTOL = 1e-9
"""Relative objective difference below which neither of two plans is better (float noise)."""


def plan_key(ev: Evaluation) -> tuple[int, float]:
    """The one ranking of plans (incumbents, local search, portfolios, LNS moves): lower is better.

    ``(number of violations, objective)``: the violations are the evaluator's
    (hard balance, hard deadlines, unserved tasks), so every valid plan ranks
    above every invalid one, and among invalid plans fewer violations come first.
    """
    return (len(ev.violations), ev.objective)


def is_better(key: tuple[int, float], than: tuple[int, float]) -> bool:
    """Whether a plan of key ``key`` ranks strictly above one of key ``than`` (:func:`plan_key`).

    Fewer violations, or as many and an objective lower by more than
    :data:`PLAN_RTOL` relative to ``max(1, |objective of than|)``.
    """
    if key[0] != than[0]:
        return key[0] < than[0]
    return key[1] < than[1] - PLAN_RTOL * max(1.0, abs(than[1]))


def routes_from_ids(ci: CompiledInstance, orders: Sequence[Sequence[str]]) -> Routes:
    """Translate task-id orders per AGV (in instance order) into index routes."""
    index = {t.id: i for i, t in enumerate(ci.instance.tasks)}
    return tuple(tuple(index[t] for t in r) for r in orders)
