"""Running a solver within the time limit on inputs of any size within the caps.

:func:`solve_within` binds the instance's key-node distances to the budget's
deadline: a solver that still needs a shortest-path row after it (a large
graph or grid map, where each row is one search over the whole map) gets
:class:`~hybrid_sched.compiled.DistanceDeadline`, and the result is
``unknown`` with no schedule (exit 4) instead of a run past the limit.
"""

from __future__ import annotations

import time
from dataclasses import replace

from hybrid_sched.compiled import CompiledInstance, DistanceDeadline, KeyDistances
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget, Solver

OUTPUT_S_PER_TASK = 3e-5
"""Seconds kept back per task for the final evaluation and the solution file (0.3 s at 10,000 tasks);
the CLI's own reserve is a constant."""
GRACE_S = 0.35
"""Seconds past the solver's deadline during which distance rows may still be made (the plan's own
evaluation); the CLI's deadline keeps 0.25 s for output and the bound allows 0.1 T + 1 s more."""


def solve_within(solver: Solver, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
    """``solver.solve(ci, budget, seed)`` with the distances bound to ``budget.deadline + GRACE_S``."""
    t0 = time.perf_counter()
    if budget.deadline is not None:
        budget = replace(budget, deadline=budget.deadline - OUTPUT_S_PER_TASK * ci.num_tasks)
    d = ci.dist
    bound = isinstance(d, KeyDistances)
    if bound:
        d.deadline = budget.deadline + GRACE_S  # type: ignore[operator]
    try:
        return solver.solve(ci, budget, seed=seed)
    except DistanceDeadline as exc:
        return build_solution(ci, solver.name, None, "unknown", runtime_s=time.perf_counter() - t0, seed=seed,
                              stats={"stop_reason": "time_limit", "distances": str(exc),
                                     "distance_rows_made": d.rows_made if bound else None})
    finally:
        if bound:
            d.deadline = None
