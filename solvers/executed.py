"""The executed-objective phase of ``ls`` and ``hybrid`` on conflict-aware instances (conflicts.md).

With ``constraints.conflicts: "avoid"`` a plan's figures come from its
execution (:func:`hybrid_sched.execute.execute`): waiting to let other AGVs
pass delays tasks, so the best conflict-free plan need not be the best
executed one. This module keeps the last part of a solver's budget for a
search that scores candidate plans through the executor:

1. :func:`reserve` executes the solver's first plan (the rule's), which
   gives a valid executed fallback and the executor's time on this
   instance, and moves the budget's deadline earlier by the phase's share
   (at least three executions' time).
2. :func:`finish` executes the search's best plan and improves it with
   moves on the task orders (relocate a task, swap two tasks, reverse a
   stretch of a route), each scored through the executor
   (:func:`hybrid_sched.execute.replan`: the AGVs a move changes are planned
   again after the others, whose timed paths stay) and
   :func:`hybrid_sched.evaluator.evaluate_executed`; the best plan ends with
   a full execution when that is better. The best executed plan
   (fewest violations, then objective: :func:`hybrid_sched.evaluator.plan_key`)
   is kept, the fallback included. A candidate whose conflict-free objective
   is not below the best executed objective is skipped without executing:
   executing never lowers an objective (conflicts.md section 4), so it
   cannot win.

Moves are drawn around the tasks the execution delays most (half of them)
or uniformly; the phase ends at the deadline or after ``max_candidates``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import Evaluation, evaluate, evaluate_executed, is_better, plan_key
from hybrid_sched.execute import execute, replan
from hybrid_sched.timed import Execution
from solvers.base import Budget

Routes = tuple[tuple[int, ...], ...]

EXECUTED_SHARE = 0.2
"""Share of the remaining budget kept for the executed phase (at least three executions' time)."""
DETERMINISTIC_CANDIDATES = 40
"""Candidates executed when the budget asks for a deterministic run (a count, not the clock)."""


@dataclass
class ExecutedStart:
    """The first plan's execution and what it cost; the phase's fallback."""

    routes: Routes
    execution: Execution
    evaluation: Evaluation
    seconds: float
    deadline: float
    deterministic: bool
    stats: dict = field(default_factory=dict)


def reserve(ci: CompiledInstance, routes: Sequence[Sequence[int]], budget: Budget) -> tuple[Budget, ExecutedStart]:
    """Execute the first plan and shorten ``budget`` by the executed phase's part.

    Returns
    -------
    (Budget, ExecutedStart)
        The budget for the solver's own search (an earlier deadline) and the start of the
        phase (give it to :func:`finish`).
    """
    t = time.monotonic()
    plan = tuple(tuple(int(j) for j in r) for r in routes)
    ex = execute(ci, plan, deadline=budget.deadline)
    seconds = time.monotonic() - t
    ev = evaluate_executed(ci, plan, ex)
    scoring = time.monotonic() - t - seconds
    # the phase stops early enough for build_solution to score the result once more
    start = ExecutedStart(plan, ex, ev, seconds, float(budget.deadline) - 2.0 * scoring, budget.deterministic)
    left = budget.remaining()
    # the solver's plan must be executed in what is kept, and may take longer than the first plan (at load 15,
    # two executions' time was too little: the solver's plan timed out and the rule's plan was returned)
    keep = min(left, max(EXECUTED_SHARE * left, 3.0 * seconds))
    search = dataclasses.replace(budget, deadline=float(budget.deadline) - keep,
                                 time_limit_s=max(0.0, budget.time_limit_s - keep))
    return search, start


def finish(ci: CompiledInstance, routes: Sequence[Sequence[int]], start: ExecutedStart, seed: int,
           stats: dict | None = None, max_candidates: int | None = None) -> tuple[Routes, Execution]:
    """The best executed plan from ``routes`` (improved until the start's deadline) and the fallback.

    Parameters
    ----------
    routes
        The solver's best plan (conflict-free objective).
    start
        From :func:`reserve`.
    stats
        Receives ``stats["executed"]``: candidates executed, skipped by the bound, improvements,
        the executed objective of the solver's plan and of the result.
    max_candidates
        A cap on executed candidates (default: :data:`DETERMINISTIC_CANDIDATES` when the budget
        was deterministic, else none).
    """
    if max_candidates is None and start.deterministic:
        max_candidates = DETERMINISTIC_CANDIDATES
    rng = np.random.default_rng(seed)
    deadline = start.deadline
    plan = tuple(tuple(int(j) for j in r) for r in routes)
    best_routes, best_ex, best_ev = start.routes, start.execution, start.evaluation
    info = {"start_objective": best_ev.objective, "candidates": 0, "skipped_by_bound": 0, "improvements": 0}
    delay = _delays(ci, best_routes, best_ev)
    if plan != start.routes:
        ex = execute(ci, plan, deadline=deadline, seed=seed)
        ev = evaluate_executed(ci, plan, ex)
        info["solver_plan_objective"] = ev.objective
        if is_better(plan_key(ev), plan_key(best_ev)):
            best_routes, best_ex, best_ev = plan, ex, ev
            delay = _delays(ci, best_routes, best_ev)
    tried: set[Routes] = {best_routes}  # plans executed already (small instances run out of new ones)
    full_routes = best_routes  # the best plan whose execution is a full one (not a re-plan of some AGVs)
    while time.monotonic() < deadline and (max_candidates is None or info["candidates"] < max_candidates):
        cand = _move(best_routes, delay, rng)
        if cand is None:
            continue
        if cand in tried or not is_better(plan_key(evaluate(ci, cand)), plan_key(best_ev)):
            info["skipped_by_bound"] += 1  # tried, or its conflict-free objective (a lower bound) is no better
            if info["skipped_by_bound"] > 50 * (info["candidates"] + 1) + 1000:
                break  # nothing below the bound is left near this plan
            continue
        info["candidates"] += 1
        tried.add(cand)
        changed = [a for a in range(len(cand)) if cand[a] != best_routes[a]]
        ex = replan(ci, cand, best_ex, changed, deadline=deadline)  # the changed AGVs planned after the others
        if ex is None:
            info["replan_failed"] = info.get("replan_failed", 0) + 1
            continue
        ev = evaluate_executed(ci, cand, ex)
        if is_better(plan_key(ev), plan_key(best_ev)):
            best_routes, best_ex, best_ev = cand, ex, ev
            delay = _delays(ci, best_routes, best_ev)
            info["improvements"] += 1
    if best_routes != full_routes and time.monotonic() < deadline:  # a full execution may do better still
        ex = execute(ci, best_routes, deadline=deadline, seed=seed)
        ev = evaluate_executed(ci, best_routes, ex)
        if is_better(plan_key(ev), plan_key(best_ev)):
            best_ex, best_ev = ex, ev
            info["full_execution_better"] = True
    info["objective"] = best_ev.objective
    if stats is not None:
        stats["executed"] = info
    return best_routes, best_ex


def _move(plan: Routes, delay: np.ndarray, rng: np.random.Generator) -> Routes | None:
    """One random relocation, swap or reversal at a delayed task (or any task); None when it is a no-op.

    ``delay[j]``: executed minus earliest completion of task ``j``.
    """
    served = [(a, i) for a, r in enumerate(plan) for i in range(len(r))]
    if not served:
        return None
    if rng.random() < 0.5:  # at one of the fifth of the tasks the execution delays most
        ranked = sorted(served, key=lambda ai: -delay[plan[ai[0]][ai[1]]])
        a, i = ranked[int(rng.integers(0, max(1, len(ranked) // 5)))]
    else:
        a, i = served[int(rng.integers(0, len(served)))]
    m = len(plan)
    routes = [list(r) for r in plan]
    kind = rng.random()
    if kind < 0.5:  # relocate
        t = routes[a].pop(i)
        b = int(rng.integers(0, m))
        routes[b].insert(int(rng.integers(0, len(routes[b]) + 1)), t)
    elif kind < 0.85:  # swap with another task
        b, j = served[int(rng.integers(0, len(served)))]
        if (a, i) == (b, j):
            return None
        routes[a][i], routes[b][j] = routes[b][j], routes[a][i]
    else:  # reverse a stretch of the route
        j = int(rng.integers(0, len(routes[a])))
        lo, hi = min(i, j), max(i, j)
        if hi - lo < 1:
            return None
        routes[a][lo:hi + 1] = routes[a][lo:hi + 1][::-1]
    out = tuple(tuple(r) for r in routes)
    return None if out == plan else out


def _delays(ci: CompiledInstance, plan: Routes, ev: Evaluation) -> np.ndarray:
    """Executed minus earliest completion per task (0 for unserved tasks)."""
    d = np.nan_to_num(ev.completion - evaluate(ci, plan).completion)
    return d
