"""Running a solver within the time limit on inputs of any size within the caps.

:func:`solve_within` binds the instance's key-node distances to the budget's
deadline: a solver that still needs a shortest-path row after it (a large
graph or grid map, where each row is one search over the whole map) gets
:class:`~hybrid_sched.compiled.DistanceDeadline`, and the result is
``unknown`` with no schedule (exit 4) instead of a run past the limit. On a
conflict-aware instance the executions that the solver's solutions start get
the same deadline (:func:`hybrid_sched.solution.execution_deadline`).
"""

from __future__ import annotations

import time
from dataclasses import replace

from hybrid_sched.compiled import CompiledInstance, DistanceDeadline, KeyDistances
from hybrid_sched.solution import Solution, build_solution, execution_deadline
from solvers.base import Budget, Solver

OUTPUT_S_PER_TASK = 3e-5
"""Seconds kept back per task for the final evaluation and the solution file (0.3 s at 10,000 tasks);
the CLI's own reserve is a constant."""
GRACE_S = 0.35
"""Seconds past the solver's deadline during which distance rows may still be made (the plan's own
evaluation); the CLI's deadline keeps up to 0.25 s for output (hybrid_sched.cli.output_reserve_s) and the bound allows
0.1 T + 1 s more."""


EXECUTED_OUTPUT_S_PER_TASK = 5e-3
"""Seconds kept back per task, on a conflict-aware instance, for what follows an execution: the executed
figures and conflict sweep and a solution file with every timed path (400 tasks of 200 AGVs: 1.9 s and 2.6 s
under a profiler, so a 20 s limit ended at 22.4 s without the reserve)."""


def _execution_deadline(ci: CompiledInstance, budget: Budget) -> float | None:
    if budget.deadline is None:
        return None
    if ci.instance.constraints.conflicts != "avoid":
        return budget.deadline + GRACE_S
    return budget.deadline - EXECUTED_OUTPUT_S_PER_TASK * ci.num_tasks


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
        with execution_deadline(_execution_deadline(ci, budget)):
            return solver.solve(ci, budget, seed=seed)
    except DistanceDeadline as exc:
        return build_solution(ci, solver.name, None, "unknown", runtime_s=time.perf_counter() - t0, seed=seed,
                              stats={"stop_reason": "time_limit", "distances": str(exc),
                                     "distance_rows_made": d.rows_made if bound else None})
    finally:
        if bound:
            d.deadline = None
