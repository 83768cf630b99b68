"""Exhaustive enumeration for tiny instances: the oracle of the tests.

Every assignment of tasks to AGVs with every order is timed by the evaluator
(an ordered partition of the tasks into one list per AGV is a permutation of
all tasks plus a split of it into consecutive pieces, so each plan is seen
exactly once). Refuses instances with more plans than :data:`MAX_PLANS`.
"""

from __future__ import annotations

import itertools
import math
import time

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.errors import SolverRefusedError
from hybrid_sched.evaluator import evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget

MAX_PLANS = 2_000_000
"""Largest number of plans enumerated (about a minute of evaluation)."""


def num_plans(num_tasks: int, num_agvs: int) -> int:
    """Number of plans: ``n! * C(n + m - 1, m - 1)``."""
    return math.factorial(num_tasks) * math.comb(num_tasks + num_agvs - 1, num_agvs - 1)


def _splits(n: int, m: int):
    """Every sequence of ``m`` piece sizes (>= 0) summing to ``n``."""
    for cuts in itertools.combinations_with_replacement(range(n + 1), m - 1):
        sizes, prev = [], 0
        for c in cuts:
            sizes.append(c - prev)
            prev = c
        sizes.append(n - prev)
        yield sizes


class BruteForceSolver:
    """Enumerate every plan; ``optimal`` or ``infeasible`` with a proof, else ``unknown`` on timeout."""

    name = "brute"

    def __init__(self, max_plans: int = MAX_PLANS):
        self.max_plans = max_plans

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        n, m = ci.num_tasks, ci.num_agvs
        total = num_plans(n, m)
        if total > self.max_plans:
            # a count past 4,300 digits cannot be formatted (int/str conversion limit): then its magnitude
            shown = f"{total:,}" if total < 10**30 else f"about 10^{int(total.bit_length() * math.log10(2))}"
            raise SolverRefusedError(
                f"--solver brute: {n} tasks x {m} AGVs is {shown} plans, above the cap of "
                f"{self.max_plans:,}; use cpsat"
            )
        splits = list(_splits(n, m))
        best, best_obj, seen = None, math.inf, 0
        complete = True
        for perm in itertools.permutations(range(n)):
            if budget.expired():
                complete = False
                break
            for sizes in splits:
                routes, i = [], 0
                for s in sizes:
                    routes.append(perm[i:i + s])
                    i += s
                ev = evaluate(ci, routes)
                seen += 1
                if ev.is_valid and ev.objective < best_obj:
                    best, best_obj = ev.routes, ev.objective
        stats = {"plans_evaluated": seen, "plans_total": total, "complete": complete,
                 "stop_reason": "complete" if complete else "time_limit"}
        if best is None:
            status = "infeasible" if complete else "unknown"
        else:
            status = "optimal" if complete else "feasible"
        return build_solution(ci, self.name, best, status, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)
