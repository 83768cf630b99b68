"""OR-Tools' vehicle routing solver as the strong heuristic peer.

Each task is a pickup-and-delivery pair of routing nodes served by one
vehicle, the delivery right after its pickup
(``AddPickupAndDelivery`` + same vehicle + ``NextVar(pickup) == delivery``).
Every AGV has its own start node and its own end node: at its start when
``return_to_start``, else a free end (zero travel from anywhere).

Dimensions, at a resolution of :data:`TIME_RES` integer steps per time unit
(and :data:`DIST_RES` per length unit):

- ``time``: per-vehicle transits (service at the node left + travel at the
  AGV's speed); the cumul of a pickup node is the pickup start (lower bound:
  the release), of a delivery node the delivery start; the start cumul is
  fixed to ``available_at``. Due times are soft upper bounds on the delivery
  (completion minus delivery service), hard ones under ``deadlines: hard``.
  The makespan is a global span cost.
- ``completion`` (only when the mean-completion weight is non-zero): a copy of
  ``time`` whose delivery cumuls carry a linear cost.
- ``distance`` (only when some AGV has a ``max_distance``): the range, a soft
  upper bound on the end cumul priced by ``mu`` (the range is soft in spec
  section 4).

Arc costs are the distance weight times the length. When that weight is 0 a
tie-break of :data:`TIE_BREAK` per length unit is used instead, so that
guided local search has arc costs to penalise.

What the routing model does not express exactly: tardiness with ``k != 1``
(priced linearly), the balance term (not priced; a ``hard`` balance is not
enforced), penalty exponents ``a != 1`` (priced linearly), and the cost
scaling rounds weights to integers. This only steers the search: the routing
time dimension lets vehicles wait, so the solver's own times are ignored;
the task orders of its routes are re-timed with the earliest timetable and
scored by the evaluator. The plan returned is the better valid one of the
routing plan and the rule plan that seeds it.

The routing solver is deterministic for a model: the seed is recorded and
otherwise unused, and it runs on one thread whatever ``budget.workers`` is.
The search stops at the time limit or, when ``budget.iterations`` is set, after
that many solutions (``solution_limit``, reproducible run to run);
``stats["stop_reason"]`` says which.
It never claims ``optimal`` or ``infeasible``.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.errors import SolverBugError
from hybrid_sched.evaluator import Evaluation, evaluate
from hybrid_sched.solution import NO_PROOF, Solution, build_solution
from solvers.base import Budget
from solvers.rule import dispatch_shortest_first

log = logging.getLogger(__name__)

TIME_RES = 100
"""Integer time steps per time unit in the routing model."""

DIST_RES = 100
"""Integer length steps per length unit in the distance dimension."""

COST_RES = 10_000
"""Integer cost steps per objective unit."""

TIE_BREAK = 1e-3
"""Arc cost per length unit when the objective has no distance weight."""

TIME_MARGIN_S = 0.15
"""Seconds kept back from the budget for model building, extraction and evaluation."""

_FEASIBLE_STATUSES = {"ROUTING_SUCCESS", "ROUTING_PARTIAL_SUCCESS_LOCAL_OPTIMUM_NOT_REACHED", "ROUTING_OPTIMAL"}
_NO_PLAN_STATUSES = {"ROUTING_NOT_SOLVED", "ROUTING_FAIL", "ROUTING_FAIL_TIMEOUT", "ROUTING_INFEASIBLE"}


def _cost(x: float) -> int:
    """An objective-unit coefficient as integer cost steps (positive weights stay positive)."""
    c = int(round(x))
    return max(c, 1) if x > 0 else c


class RoutingSolver:
    """OR-Tools routing (pickup-and-delivery with time windows), guided local search.

    Parameters
    ----------
    metaheuristic
        Name of a ``routing_enums_pb2.LocalSearchMetaheuristic`` value.
    first_solution
        Name of a ``routing_enums_pb2.FirstSolutionStrategy`` value, used when
        the rule plan cannot seed the search.
    """

    name = "routing"

    def __init__(self, metaheuristic: str = "GUIDED_LOCAL_SEARCH",
                 first_solution: str = "PARALLEL_CHEAPEST_INSERTION", stall_solutions: int = 2000):
        self.metaheuristic = metaheuristic
        self.first_solution = first_solution
        self.stall_solutions = int(stall_solutions)
        """The search ends (``stop_reason`` ``"stall"``) after this many solutions in a row without a lower
        routing cost: nothing is left to do, so a huge time limit does not keep it running (0: never)."""

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        t0 = time.perf_counter()
        from solvers.rule import fallback_solution, oversize

        too_big = oversize(ci, budget)  # OR-Tools routing holds a (2n + 2m)^2 callback matrix
        if too_big:
            return fallback_solution(ci, budget, self.name, too_big, seed=seed, t0=t0)
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        n, m = ci.num_tasks, ci.num_agvs
        D = np.asarray(ci.dist, dtype=float)
        speed = np.asarray(ci.speed, dtype=float)

        # -- data: routing nodes ------------------------------------------------------
        # Nodes 2j (pickup of task j) and 2j+1 (its delivery), then one start per AGV,
        # then one end per AGV. loc[k] is a key node, or -1 for a free end.
        num_nodes = 2 * n + 2 * m
        loc = np.full(num_nodes, -1, dtype=np.int64)
        service = np.zeros(num_nodes)
        loc[0:2 * n:2] = ci.pickup
        loc[1:2 * n:2] = ci.delivery
        service[0:2 * n:2] = ci.pickup_service
        service[1:2 * n:2] = ci.delivery_service
        starts = [2 * n + a for a in range(m)]
        ends = [2 * n + m + a for a in range(m)]
        loc[starts] = ci.agv_start
        if con.return_to_start:
            loc[ends] = ci.agv_start
        length = np.zeros((num_nodes, num_nodes))
        known = loc >= 0
        length[np.ix_(known, known)] = D[np.ix_(loc[known], loc[known])]

        manager = pywrapcp.RoutingIndexManager(num_nodes, m, starts, ends)
        routing = pywrapcp.RoutingModel(manager)
        solver = routing.solver()
        index = [manager.NodeToIndex(k) for k in range(2 * n)]

        # -- arc costs: distance weight (or a tie-break) per length unit --------------
        per_length = obj.distance if obj.distance > 0 else TIE_BREAK
        arc = np.rint(length * per_length * COST_RES).astype(np.int64).tolist()
        arc_cb = routing.RegisterTransitMatrix(arc)
        routing.SetArcCostEvaluatorOfAllVehicles(arc_cb)

        # -- time dimension: service at the node left plus travel at the AGV's speed --
        horizon = float(max(ci.available_at.max(), ci.release.max())) + float(
            ((length.max(axis=0)[: 2 * n] / speed.min()) + service[: 2 * n]).sum()) + float(length.max() / speed.min())
        cap = int(math.ceil(horizon * TIME_RES)) + 1
        # One transit matrix per distinct speed (fleets usually share a few speeds).
        by_speed: dict[float, int] = {}
        for sp in sorted(set(speed.tolist())):
            tt = np.rint((service[:, None] + length / sp) * TIME_RES).astype(np.int64)
            by_speed[sp] = routing.RegisterTransitMatrix(tt.tolist())
        time_cbs = [by_speed[sp] for sp in speed.tolist()]
        routing.AddDimensionWithVehicleTransits(time_cbs, cap, cap, False, "time")
        time_dim = routing.GetDimensionOrDie("time")
        for a in range(m):
            t_avail = int(round(ci.available_at[a] * TIME_RES))
            time_dim.CumulVar(routing.Start(a)).SetRange(t_avail, t_avail)
        # Makespan: span of the latest end over the earliest (fixed) start.
        if obj.makespan > 0:
            time_dim.SetGlobalSpanCostCoefficient(_cost(obj.makespan * COST_RES / TIME_RES))

        # Pickup and delivery: same vehicle, the delivery right after its pickup.
        for j in range(n):
            p, d = index[2 * j], index[2 * j + 1]
            routing.AddPickupAndDelivery(p, d)
            solver.Add(routing.VehicleVar(p) == routing.VehicleVar(d))
            solver.Add(routing.NextVar(p) == d)
            solver.Add(time_dim.CumulVar(p) <= time_dim.CumulVar(d))
            # Release: the pickup starts no earlier.
            time_dim.CumulVar(p).SetMin(int(round(ci.release[j] * TIME_RES)))

        # Due times on the delivery start (completion minus the delivery service).
        if con.deadlines != "off":
            for j in range(n):
                if not math.isfinite(ci.due[j]):
                    continue
                latest = int(math.floor((ci.due[j] - ci.delivery_service[j]) * TIME_RES + 1e-6))
                d = index[2 * j + 1]
                if con.deadlines == "hard":
                    time_dim.CumulVar(d).SetMax(max(latest, 0))
                elif obj.alpha * ci.weight[j] > 0:
                    coef = _cost(obj.alpha * ci.weight[j] * COST_RES / TIME_RES)
                    time_dim.SetCumulVarSoftUpperBound(d, latest, coef)

        # Mean completion: a copy of the time dimension pricing every delivery start.
        if obj.mean_completion > 0:
            routing.AddDimensionWithVehicleTransits(time_cbs, cap, cap, False, "completion")
            comp_dim = routing.GetDimensionOrDie("completion")
            coef = _cost(obj.mean_completion / n * COST_RES / TIME_RES)
            for a in range(m):
                t_avail = int(round(ci.available_at[a] * TIME_RES))
                comp_dim.CumulVar(routing.Start(a)).SetRange(t_avail, t_avail)
            for j in range(n):
                comp_dim.CumulVar(index[2 * j]).SetMin(int(round(ci.release[j] * TIME_RES)))
                comp_dim.SetCumulVarSoftUpperBound(index[2 * j + 1], 0, coef)

        # Range: distance dimension, soft upper bound at each AGV's end.
        limited = [a for a in range(m) if math.isfinite(ci.max_distance[a])]
        if limited and con.mu > 0:
            dist_cb = routing.RegisterTransitMatrix(np.rint(length * DIST_RES).astype(np.int64).tolist())
            dcap = int(math.ceil(length.sum(axis=1).max() * DIST_RES * 2)) + 1
            routing.AddDimension(dist_cb, 0, dcap, True, "distance")
            dist_dim = routing.GetDimensionOrDie("distance")
            coef = _cost(con.mu * COST_RES / DIST_RES)
            for a in limited:
                dist_dim.SetCumulVarSoftUpperBound(routing.End(a), int(ci.max_distance[a] * DIST_RES), coef)

        # -- search parameters ------------------------------------------------------------
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, self.first_solution)
        params.local_search_metaheuristic = getattr(routing_enums_pb2.LocalSearchMetaheuristic, self.metaheuristic)

        rule_routes = dispatch_shortest_first(ci)
        rule_ev = evaluate(ci, rule_routes)
        stats: dict = {"time_res": TIME_RES, "cost_res": COST_RES, "metaheuristic": self.metaheuristic,
                       "seed_unused": True}
        found: Evaluation | None = None
        status_name = "ROUTING_NOT_SOLVED"
        hint = None
        stall = {"best": None, "since": 0, "stopped": False}

        def _at_solution() -> None:
            cost = routing.CostVar().Max()
            if stall["best"] is None or cost < stall["best"]:
                stall.update(best=cost, since=0)
                return
            stall["since"] += 1
            if self.stall_solutions and stall["since"] >= self.stall_solutions and not stall["stopped"]:
                stall["stopped"] = True
                routing.solver().FinishCurrentSearch()

        routing.AddAtSolutionCallback(_at_solution)
        if budget.remaining() > TIME_MARGIN_S:
            # Closing the model and reading the hint take time on large instances: the search
            # limit is set after them.
            params.time_limit.FromMilliseconds(max(1, int((budget.remaining() - TIME_MARGIN_S) * 1000)))
            routing.CloseModelWithParameters(params)
            hint_routes = [[index[2 * j + s] for j in r for s in (0, 1)] for r in rule_routes]
            hint = routing.ReadAssignmentFromRoutes(hint_routes, True)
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
            stats["stop_reason"] = "stall" if stall["stopped"] else "time_limit" if searched >= 0.95 * left else \
                "solution_limit" if budget.iterations is not None else "search_done"
            status_name = routing_enums_pb2.RoutingSearchStatus.Value.Name(routing.status())
            if status_name == "ROUTING_INVALID":
                raise SolverBugError(f"solver {self.name!r}: OR-Tools rejects the routing model (ROUTING_INVALID)")
            if assignment is not None and status_name in _FEASIBLE_STATUSES:
                found = evaluate(ci, _extract(routing, manager, assignment, n, m))
                stats["routing_cost"] = assignment.ObjectiveValue()
            elif status_name not in _NO_PLAN_STATUSES:
                log.warning("routing: unexpected status %s", status_name)
        stats["routing_status"] = status_name

        # The better valid plan of the routing search and its seed; else the best attempt.
        candidates = [(ev, src) for ev, src in ((found, "routing"), (rule_ev, "rule")) if ev is not None]
        valid = [(ev, src) for ev, src in candidates if ev.is_valid]
        ev, src = min(valid, key=lambda c: c[0].objective) if valid else candidates[0]
        stats["plan_from"] = src
        return build_solution(ci, self.name, ev.routes, NO_PROOF, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)


def _extract(routing, manager, assignment, n: int, m: int) -> tuple[tuple[int, ...], ...]:
    """Task orders of the routes: every pickup node visited, in order."""
    routes = []
    for a in range(m):
        idx = routing.Start(a)
        route = []
        while not routing.IsEnd(idx):
            node = manager.IndexToNode(idx)
            if node < 2 * n and node % 2 == 0:
                route.append(node // 2)
            idx = assignment.Value(routing.NextVar(idx))
        routes.append(tuple(route))
    return tuple(routes)
