"""The OR-Tools routing model of the scheduling problem: one routing node per task.

An AGV carries one load at a time, so a task is one contiguous leg (empty to
the pickup, load, loaded to the delivery, unload) and can be one routing node:
arriving at node ``j`` means completing task ``j``. Nodes ``0 .. n-1`` are the
tasks, then one start node per AGV, then one end node per AGV (at its start
when ``return_to_start``, else a free end: zero travel from anywhere).

Sections, as in the OR-Tools samples (all times at :data:`TIME_RES` integer
steps per time unit, lengths at :data:`DIST_RES` steps per length unit, costs
at :data:`COST_RES` steps per objective unit):

- ``time`` dimension, cumul of task node ``j`` = its completion. The transit
  ``i -> j`` at speed ``v`` is ``(empty(delivery_i, pickup_j) + loaded_j) / v
  + services_j``, one transit matrix per distinct speed. Slack is free, so the
  wait for a release lies between two tasks; the release is the lower bound
  ``release_j + services_j + loaded_j / v`` of the cumul, exact when all AGVs
  share one speed; with several speeds the bound at the fastest speed goes on
  the cumul and the exact one (the speed of the AGV serving ``j``) is a
  constraint on the vehicle variable. Every start cumul is 0 and the arcs
  out of AGV ``a``'s start node carry its ``available_at`` (only ``a`` leaves
  that node, so the transit matrices stay shared), so that the
  end cumul is the AGV's finishing time ``T_a`` (the return leg included).
  Every cost of the model is non-decreasing in the times, so the cheapest
  cumuls of a route are its earliest timetable (spec section 3): the model is
  exact for a plan, up to the rounding of times to steps.
- Hard deadlines: cumul upper bounds (completion <= due).
- Soft tardiness ``alpha * w_j * T_j^k``: soft upper bounds at the due time,
  linear for ``k = 1``; for other ``k`` a convex piecewise-linear function,
  the chords of ``T^k`` through :func:`tardiness_hinges` breakpoints, as a sum
  of hinges ``slope * max(0, C_j - due_j - offset)``, one soft upper bound
  per hinge. A cumul takes one soft upper bound per dimension, so the
  hinges (and the mean completion's ``max(0, C_j - 0)``) beyond the first
  go on copies of ``time`` (same transits, same bounds: their cheapest
  cumuls are the same earliest timetable).
- Makespan: the global span cost of ``time``: the latest end of the AGVs
  used minus their start, 0 (the start at 0 keeps this exact whatever AGVs
  are used). OR-Tools leaves unused AGVs out of the span: an unused AGV whose
  ``available_at`` is later than every used AGV's finish sets the makespan
  without the model seeing it (the evaluator does).
- Range (always soft, spec section 4): a ``distance`` dimension, soft upper
  bound ``max_distance`` on the end of each limited AGV priced by ``mu``
  (exact for ``penalty.a = 1``, linear otherwise).
- Distance weight: the arc cost, per length unit; when it is 0 a tie-break of
  ``tie_break`` per length unit (guided local search penalises arcs and needs
  arc costs).

What the model does not express: the balance term (soft: not priced; hard:
not enforced) and penalty exponents ``a != 1`` on the range. The solver
scores every visited plan with the evaluator, which prices and checks both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance

TIME_RES = 100
"""Integer time steps per time unit in the routing model."""

DIST_RES = 100
"""Integer length steps per length unit in the distance dimension."""

COST_RES = 1_000_000
"""Integer cost steps per objective unit."""

TIE_BREAK = 0.05
"""Default arc cost per length unit when the objective has no distance weight (tuned on medium and large
200-task files at 10 s: 0.05 against 1e-3, 0.02, 0.15; benchmarks/routing-peer/README.md)."""

TARDINESS_BREAKS = (0.0, 1.0, 3.0, 9.0)
"""Breakpoints of the piecewise-linear ``T^k`` (``k != 1``), in units of the mean task duration."""


def _cost(x: float) -> int:
    """An objective-unit coefficient as integer cost steps (positive weights stay positive)."""
    c = int(round(x))
    return max(c, 1) if x > 0 else c


def tardiness_hinges(k: float, scale: float, breaks: tuple[float, ...] = TARDINESS_BREAKS
                     ) -> tuple[tuple[float, float], ...]:
    """A convex piecewise-linear stand-in for ``T^k`` as hinges ``(offset, slope)``.

    ``f(T) = sum(slope * max(0, T - offset))`` interpolates ``T^k`` at the
    breakpoints ``scale * breaks`` (chords) and continues the last chord's
    slope beyond them. For ``k = 1`` it is ``T`` itself (one hinge, slope 1).
    Every slope is positive, so ``f`` is non-decreasing and convex.

    Parameters
    ----------
    k
        The tardiness exponent (>= 1).
    scale
        Time units per breakpoint unit (> 0).
    """
    if k == 1:
        return ((0.0, 1.0),)
    xs = [scale * b for b in breaks]
    chord = [(xs[i + 1] ** k - xs[i] ** k) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
    slopes = [chord[0]] + [chord[i] - chord[i - 1] for i in range(1, len(chord))]
    return tuple((xs[i], s) for i, s in enumerate(slopes))


def hinge_value(hinges: tuple[tuple[float, float], ...], t: float) -> float:
    """``sum(slope * max(0, t - offset))``: the value of :func:`tardiness_hinges` at ``t``."""
    return float(sum(s * max(0.0, t - o) for o, s in hinges))


@dataclass(frozen=True)
class TaskRoutingModel:
    """A built routing model: OR-Tools objects stay inside ``solvers.routing*``.

    Attributes
    ----------
    manager, routing
        The ``RoutingIndexManager`` and the ``RoutingModel``.
    task_index
        Routing index of every task node (task ``j`` at ``task_index[j]``).
    num_time_dims
        ``time`` plus its copies that carry further soft upper bounds.
    exact_release
        Whether the release is a plain cumul bound (one speed) rather than a vehicle constraint.
    """

    manager: object
    routing: object
    task_index: tuple[int, ...]
    num_time_dims: int
    exact_release: bool

    def decode(self, next_of) -> tuple[tuple[int, ...], ...]:
        """Task orders of the routes; ``next_of(index)`` gives the successor of a routing index."""
        routing, n = self.routing, len(self.task_index)
        routes = []
        for a in range(routing.vehicles()):
            idx = routing.Start(a)
            route = []
            idx = next_of(idx)
            while not routing.IsEnd(idx):
                node = self.manager.IndexToNode(idx)
                if node < n:
                    route.append(node)
                idx = next_of(idx)
            routes.append(tuple(route))
        return tuple(routes)

    def routes_as_indices(self, routes) -> list[list[int]]:
        """Task orders as routing indices (for ``ReadAssignmentFromRoutes``)."""
        return [[self.task_index[j] for j in r] for r in routes]


def build_model(ci: CompiledInstance, tie_break: float = TIE_BREAK) -> TaskRoutingModel:
    """The one-node-per-task routing model of ``ci`` (module docstring)."""
    from ortools.constraint_solver import pywrapcp

    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n, m = ci.num_tasks, ci.num_agvs
    D = np.asarray(ci.dist, dtype=float)
    speed = np.asarray(ci.speed, dtype=float)

    # -- data: where each node is left from and arrived at ------------------------------
    # A task node is arrived at its pickup and left from its delivery; an AGV start at its
    # start node; an end at the start (return_to_start) or nowhere (free end: -1).
    num_nodes = n + 2 * m
    arrive_at = np.full(num_nodes, -1, dtype=np.int64)
    leave_from = np.full(num_nodes, -1, dtype=np.int64)
    arrive_at[:n] = ci.pickup
    leave_from[:n] = ci.delivery
    starts = list(range(n, n + m))
    ends = list(range(n + m, n + 2 * m))
    leave_from[starts] = ci.agv_start
    if con.return_to_start:
        arrive_at[ends] = ci.agv_start
    # length[i, j]: empty travel i -> j plus, into a task, its loaded leg; 0 into a free end
    # and into start nodes (never entered).
    length = np.zeros((num_nodes, num_nodes))
    src, dst = leave_from >= 0, arrive_at >= 0
    length[np.ix_(src, dst)] = D[np.ix_(leave_from[src], arrive_at[dst])]
    loaded = np.asarray(ci.loaded_dist, dtype=float)
    service = np.asarray(ci.pickup_service, dtype=float) + np.asarray(ci.delivery_service, dtype=float)
    length[:, :n] += loaded[None, :]
    length[np.arange(n), np.arange(n)] = 0.0  # no self-arcs in routing; keep them cheap and harmless
    length[ends, :] = 0.0

    manager = pywrapcp.RoutingIndexManager(num_nodes, m, starts, ends)
    routing = pywrapcp.RoutingModel(manager)
    solver = routing.solver()
    task_index = tuple(manager.NodeToIndex(j) for j in range(n))

    # -- arc costs: distance weight (or a tie-break) per length unit -------------------
    per_length = obj.distance if obj.distance > 0 else tie_break
    arc_cb = routing.RegisterTransitMatrix(np.rint(length * per_length * COST_RES).astype(np.int64).tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(arc_cb)

    # -- time dimensions: cumul of a task node = its completion ------------------------
    into_service = np.zeros(num_nodes)
    into_service[:n] = service
    out_wait = np.zeros(num_nodes)  # leaving AGV a's start: its available_at
    out_wait[starts] = ci.available_at
    distinct = sorted(set(speed.tolist()))
    by_speed = {sp: routing.RegisterTransitMatrix(np.rint(
        (length / sp + into_service[None, :] + out_wait[:, None]) * TIME_RES).astype(np.int64).tolist())
        for sp in distinct}
    time_cbs = [by_speed[sp] for sp in speed.tolist()]
    horizon = (float(max(ci.available_at.max(), ci.release.max())) + float(service.sum())
               + float(length.max(axis=0).sum()) / float(speed.min()))
    cap = int(math.ceil(horizon * TIME_RES)) + 1
    exact_release = len(distinct) == 1
    # Earliest completion of each task when started at its release, at each AGV's speed.
    release_done = np.rint((ci.release[None, :] + service[None, :] + loaded[None, :] / speed[:, None])
                           * TIME_RES).astype(np.int64)  # (m, n)

    # Soft upper bounds (bound in steps, coefficient per step) wanted on each task's completion.
    wanted: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    if con.deadlines == "soft":
        mean_task = float(service.mean() + loaded.mean() / speed.mean() + D.mean() / speed.mean())
        hinges = tardiness_hinges(obj.k, max(mean_task, 1.0 / TIME_RES))
        for j in range(n):
            if math.isfinite(ci.due[j]) and obj.alpha * ci.weight[j] > 0:
                for offset, slope in hinges:
                    wanted[j].append((int(math.floor((ci.due[j] + offset) * TIME_RES + 1e-6)),
                                      _cost(obj.alpha * ci.weight[j] * slope * COST_RES / TIME_RES)))
    if obj.mean_completion > 0:
        coef = _cost(obj.mean_completion / n * COST_RES / TIME_RES)
        for j in range(n):
            wanted[j].append((0, coef))
    num_dims = max(1, max(len(w) for w in wanted))

    for d in range(num_dims):
        name = "time" if d == 0 else f"time{d}"
        routing.AddDimensionWithVehicleTransits(time_cbs, cap, cap, False, name)
        dim = routing.GetDimensionOrDie(name)
        for a in range(m):
            dim.CumulVar(routing.Start(a)).SetRange(0, 0)
        # Release: the pickup starts no earlier (module docstring).
        fastest = release_done.min(axis=0).tolist()
        for j in range(n):
            cumul = dim.CumulVar(task_index[j])
            cumul.SetMin(fastest[j])
            if not exact_release and ci.release[j] > 0:
                solver.Add(cumul >= solver.Element(release_done[:, j].tolist(), routing.VehicleVar(task_index[j])))
        for j in range(n):
            if d < len(wanted[j]):
                bound, coef = wanted[j][d]
                dim.SetCumulVarSoftUpperBound(task_index[j], bound, coef)
        if d == 0:
            time_dim = dim

    # Hard deadlines: completion <= due.
    if con.deadlines == "hard":
        for j in range(n):
            if math.isfinite(ci.due[j]):
                time_dim.CumulVar(task_index[j]).SetMax(max(0, int(math.floor(ci.due[j] * TIME_RES + 1e-6))))

    # Makespan: span of the latest end over the earliest (fixed) start.
    if obj.makespan > 0:
        time_dim.SetGlobalSpanCostCoefficient(_cost(obj.makespan * COST_RES / TIME_RES))

    # Range: the distance dimension, a soft upper bound at each limited AGV's end.
    limited = [a for a in range(m) if math.isfinite(ci.max_distance[a])]
    if limited and con.mu > 0:
        dist_cb = routing.RegisterTransitMatrix(np.rint(length * DIST_RES).astype(np.int64).tolist())
        dcap = int(math.ceil(length.max(axis=0).sum() * DIST_RES)) + 1
        routing.AddDimension(dist_cb, 0, dcap, True, "distance")
        dist_dim = routing.GetDimensionOrDie("distance")
        coef = _cost(con.mu * COST_RES / DIST_RES)
        for a in limited:
            dist_dim.SetCumulVarSoftUpperBound(routing.End(a), int(ci.max_distance[a] * DIST_RES), coef)

    return TaskRoutingModel(manager=manager, routing=routing, task_index=task_index, num_time_dims=num_dims,
                            exact_release=exact_release)
