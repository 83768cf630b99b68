"""OR-Tools' vehicle routing solver as the strong heuristic peer.

The model (:mod:`solvers.routing_model`) has one routing node per task, exact
for a plan up to the rounding of times to integer steps, except for the
balance term and range exponents ``a != 1``, which it does not price.

The search starts from ``first_solution`` (default
``LOCAL_CHEAPEST_COST_INSERTION``, which inserts each task where the model's
whole cost rises least; ``"RULE"`` starts from the rule plan instead) and
improves it with guided local search. A solution callback decodes every plan
the search visits and scores it with the evaluator; the plan returned is the
best of them and of the rule plan under the one ranking
(:func:`hybrid_sched.evaluator.plan_key`), so the terms the model does not
price still choose the plan. A hard balance is not enforced by the model: the
evaluator checks it, and a plan that breaks it is returned ``unknown`` with
its violation.

The routing solver is deterministic for a model: the seed is recorded and
otherwise unused, and it runs on one thread whatever ``budget.workers`` is.
The search stops at the time limit, after ``stall_solutions`` solutions in a
row without a lower routing cost, or, when ``budget.iterations`` is set,
after that many solutions (``solution_limit``, reproducible run to run);
``stats["stop_reason"]`` says which. It never claims ``optimal`` or
``infeasible``.
"""

from __future__ import annotations

import logging
import time

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.errors import SolverBugError
from hybrid_sched.solution import NO_PROOF, Solution, build_solution
from solvers.base import Budget
from solvers.incumbent import Incumbent
from solvers.routing_model import COST_RES, TIE_BREAK, TIME_RES, build_model
from solvers.rule import dispatch_shortest_first, fallback_solution, oversize

log = logging.getLogger(__name__)

TIME_MARGIN_S = 0.15
"""Seconds kept back from the budget for model building, extraction and evaluation."""

RULE_START = "RULE"
"""``first_solution`` value that starts the search from the rule plan."""

INSERTION_S_PER_STEP = 8e-6
"""Seconds per step of the cost-based insertion heuristics, ``n (n + m) (1 + n / m)`` steps in all (each task
tried at every position of every route, each try timed along its route): 200 tasks on 20 AGVs took 2.0 s at
load 8 and 4.5-5.0 s at load 16-18 on this project's 2-core machine (benchmarks/routing-peer/), 3.9 s here.
They do not watch the time limit, so they run only when this estimate fits in :data:`INSERTION_SHARE` of the
time left; otherwise the search starts from the rule plan."""

INSERTION_SHARE = 0.75
"""Share of the time left that the estimated insertion time may take."""

_COST_INSERTIONS = {"LOCAL_CHEAPEST_COST_INSERTION", "BEST_INSERTION", "PARALLEL_CHEAPEST_INSERTION",
                    "SEQUENTIAL_CHEAPEST_INSERTION", "LOCAL_CHEAPEST_INSERTION"}


def insertion_seconds(num_tasks: int, num_agvs: int) -> float:
    """Estimated seconds of a cost-based insertion first solution (:data:`INSERTION_S_PER_STEP`)."""
    return INSERTION_S_PER_STEP * num_tasks * (num_tasks + num_agvs) * (1 + num_tasks / num_agvs)

_FEASIBLE_STATUSES = {"ROUTING_SUCCESS", "ROUTING_PARTIAL_SUCCESS_LOCAL_OPTIMUM_NOT_REACHED", "ROUTING_OPTIMAL"}
_NO_PLAN_STATUSES = {"ROUTING_NOT_SOLVED", "ROUTING_FAIL", "ROUTING_FAIL_TIMEOUT", "ROUTING_INFEASIBLE"}


def _not_in_model(ci: CompiledInstance) -> list[str]:
    """The terms of this instance's objective and constraints that the routing model does not price exactly."""
    inst = ci.instance
    con = inst.constraints
    out = []
    if con.balance != "off":
        out.append(f"balance ({con.balance}: checked and priced by the evaluator only)")
    if con.deadlines == "soft" and inst.objective.k != 1:
        out.append(f"tardiness k={inst.objective.k:g} (piecewise linear)")
    if con.a != 1 and any(x < float("inf") for x in ci.max_distance.tolist()):
        out.append(f"range exponent a={con.a:g} (linear)")
    return out


class RoutingSolver:
    """OR-Tools routing, one node per task, guided local search re-scored by the evaluator.

    Parameters
    ----------
    metaheuristic
        Name of a ``routing_enums_pb2.LocalSearchMetaheuristic`` value.
    first_solution
        Name of a ``routing_enums_pb2.FirstSolutionStrategy`` value, or
        :data:`RULE_START` to start from the rule plan.
    stall_solutions
        The search ends (``stop_reason`` ``"stall"``) after this many solutions in a row without a
        lower routing cost: nothing is left to do, so a huge time limit does not keep it running
        (0: never).
    tie_break
        Arc cost per length unit when the objective has no distance weight.
    gls_lambda
        ``guided_local_search_lambda_coefficient``.
    lns_time_limit_s
        ``lns_time_limit`` of the search parameters.
    disable_scheduling
        ``disable_scheduling_beware_this_may_degrade_performance``: every cost of the model is
        non-decreasing in the times, so the earliest cumuls that propagation gives are the cheapest
        and the LP scheduling filters only cost time (the insertion start ran 2.3 s instead of 6.5 s
        on 200 tasks, to the same plan).
    full_propagation
        ``use_full_propagation``.
    """

    name = "routing"

    def __init__(self, metaheuristic: str = "GUIDED_LOCAL_SEARCH",
                 first_solution: str = "LOCAL_CHEAPEST_COST_INSERTION", stall_solutions: int = 2000,
                 tie_break: float = TIE_BREAK, gls_lambda: float = 0.1, lns_time_limit_s: float = 0.1,
                 disable_scheduling: bool = True, full_propagation: bool = False, insertion_only: bool = False,
                 hint_routes=None):
        self.metaheuristic = metaheuristic
        # with first_solution "RULE": the plan the search starts from instead of the rule plan (the hybrid's
        # incumbent); offered to the incumbent too, so the plan returned is never worse than it
        self.hint_routes = None if hint_routes is None else tuple(tuple(int(j) for j in r) for r in hint_routes)
        self.insertion_only = bool(insertion_only)  # hybrid's stage: no plan rather than the rule plan's search
        self.first_solution = first_solution
        self.stall_solutions = int(stall_solutions)
        self.tie_break = float(tie_break)
        self.gls_lambda = float(gls_lambda)
        self.lns_time_limit_s = float(lns_time_limit_s)
        self.disable_scheduling = bool(disable_scheduling)
        self.full_propagation = bool(full_propagation)

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        t0 = time.perf_counter()
        too_big = oversize(ci, budget)  # OR-Tools routing holds (n + 2m)^2 transit matrices
        if too_big:
            return fallback_solution(ci, budget, self.name, too_big, seed=seed, t0=t0)

        best = Incumbent()
        rule_routes = dispatch_shortest_first(ci)
        best.offer(ci, rule_routes, "rule")
        start_routes = rule_routes
        if self.hint_routes is not None:
            if len(self.hint_routes) != ci.num_agvs:
                raise ValueError(f"hint_routes: expected {ci.num_agvs} routes, got {len(self.hint_routes)}")
            best.offer(ci, self.hint_routes, "hint")
            start_routes = self.hint_routes
        model = build_model(ci, tie_break=self.tie_break)
        routing = model.routing
        stats: dict = {"time_res": TIME_RES, "cost_res": COST_RES, "metaheuristic": self.metaheuristic,
                       "first_solution": self.first_solution, "time_dims": model.num_time_dims,
                       "exact_release": model.exact_release, "seed_unused": True,
                       "not_in_model": _not_in_model(ci)}

        params = pywrapcp.DefaultRoutingSearchParameters()
        params.local_search_metaheuristic = getattr(routing_enums_pb2.LocalSearchMetaheuristic, self.metaheuristic)
        params.guided_local_search_lambda_coefficient = self.gls_lambda
        params.lns_time_limit.FromMilliseconds(max(1, int(self.lns_time_limit_s * 1000)))
        params.disable_scheduling_beware_this_may_degrade_performance = self.disable_scheduling
        params.use_full_propagation = self.full_propagation
        start = self.first_solution
        if start in _COST_INSERTIONS and insertion_seconds(ci.num_tasks, ci.num_agvs) > \
                INSERTION_SHARE * (budget.remaining() - TIME_MARGIN_S):
            start = RULE_START
            if self.insertion_only:
                stats["stop_reason"] = "the cheapest insertion does not fit in the time left"
                return build_solution(ci, self.name, None, "unknown", runtime_s=time.perf_counter() - t0,
                                      seed=seed, stats=stats)
        stats["first_solution"] = start
        hinted = start == RULE_START
        if not hinted:
            params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, start)

        # Every visited plan is scored by the evaluator; the stall rule counts routing costs.
        seen = {"solutions": 0, "best_cost": None, "since": 0, "stopped": False, "first_s": None}
        next_var = [routing.NextVar(i) for i in range(routing.Size())]

        def _at_solution() -> None:
            seen["solutions"] += 1
            if seen["first_s"] is None:
                seen["first_s"] = time.perf_counter() - t0
            best.offer(ci, model.decode(lambda i: next_var[i].Value()), "routing")
            cost = routing.CostVar().Max()
            if seen["best_cost"] is None or cost < seen["best_cost"]:
                seen.update(best_cost=cost, since=0)
                return
            seen["since"] += 1
            if self.stall_solutions and seen["since"] >= self.stall_solutions and not seen["stopped"]:
                seen["stopped"] = True
                routing.solver().FinishCurrentSearch()

        routing.AddAtSolutionCallback(_at_solution)
        status_name = "ROUTING_NOT_SOLVED"
        hint = None
        if budget.remaining() > TIME_MARGIN_S:
            # Closing the model (and reading the hint) takes time on large instances: the search
            # limit is set after them.
            params.time_limit.FromMilliseconds(max(1, int((budget.remaining() - TIME_MARGIN_S) * 1000)))
            routing.CloseModelWithParameters(params)
            if hinted:
                hint = routing.ReadAssignmentFromRoutes(model.routes_as_indices(start_routes), True)
                stats["hinted"] = hint is not None
        left = budget.remaining() - TIME_MARGIN_S
        if left > 0.01:
            params.time_limit.FromMilliseconds(max(1, int(left * 1000)))
            if budget.iterations is not None:
                # A work limit makes the search reproducible (same model, same solutions).
                params.solution_limit = max(1, int(budget.iterations))
            search_t0 = time.monotonic()
            if hint is not None:
                assignment = routing.SolveFromAssignmentWithParameters(hint, params)
            else:
                assignment = routing.SolveWithParameters(params)
            searched = time.monotonic() - search_t0
            stats["search_s"] = round(searched, 3)
            stats["stop_reason"] = "stall" if seen["stopped"] else "time_limit" if searched >= 0.95 * left else \
                "solution_limit" if budget.iterations is not None else "search_done"
            status_name = routing_enums_pb2.RoutingSearchStatus.Value.Name(routing.status())
            if status_name == "ROUTING_INVALID":
                raise SolverBugError(f"solver {self.name!r}: OR-Tools rejects the routing model (ROUTING_INVALID)")
            if assignment is not None and status_name in _FEASIBLE_STATUSES:
                best.offer(ci, model.decode(lambda i: assignment.Value(routing.NextVar(i))), "routing")
                stats["routing_cost"] = assignment.ObjectiveValue()
            elif status_name not in _NO_PLAN_STATUSES:
                log.warning("routing: unexpected status %s", status_name)
        stats.update(routing_status=status_name, solutions=seen["solutions"], plan_from=best.source,
                     first_solution_s=None if seen["first_s"] is None else round(seen["first_s"], 3))
        return build_solution(ci, self.name, best.routes, NO_PROOF, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)
