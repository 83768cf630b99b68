"""The route MILP of the ``mip`` solver: set partitioning over enumerated routes (HiGHS).

The route model (``timing="routes"``, :class:`_RouteModel`) is a second MILP: one binary per
(AGV, ordered route), costed by the evaluator's ``serve`` timing, with one route per AGV and
each task covered once, ``T_max`` and the balance term as rows. It needs an incumbent: routes
are enumerated by extension and dropped when a lower bound on ``F`` of any plan using them (or
an extension) exceeds the incumbent's cost, or when another route of the same AGV over the same
tasks ending at the same task dominates them (:func:`_undominated`); on the small instances this
leaves thousands of routes and an LP that is nearly integral. ``timing="auto"`` (the default)
tries it first and falls back to the arc phases when enumeration passes
:data:`MAX_ROUTE_COLUMNS` routes or :data:`ROUTE_ENUMERATION_SHARE` of the time.

The enumeration is bounded by the clock (``deadline``) and by memory: past ``max_columns``
routes kept, labels kept of one length, or ``2 * max_columns`` extensions of one length it
raises :class:`TooManyRoutes` and the solver goes on with the arc model.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import HARD_TOLERANCE, Evaluation, serve
from solvers.mip_arc import ArcModel
from solvers.mip_rows import Power, Rows, balance_rows, initial_tangents, twin_pairs

MAX_ROUTE_COLUMNS = 400_000
"""Default cap of the route enumeration (routes kept; see the module docstring)."""


class RouteModel:
    """Set-partitioning MILP over enumerated routes (``timing="routes"``).

    Same interface as :class:`~solvers.mip_arc.ArcModel`.

    Column ``z[a, r] = 1`` when AGV ``a`` drives route ``r`` (an ordered task list), timed by the
    evaluator's :func:`~hybrid_sched.evaluator.serve`; its cost is the route's own part of ``F``
    (tardiness, mean-completion share, distance, range penalty), exact for every ``k`` and ``a``.
    ``T_a = sum_r T(r) z[a, r] + available_at_a o_a``, ``T_max >= T_a``, and the balance row as in
    the arc model. Routes are enumerated by extension, pruned when a lower bound on ``F`` of any
    plan containing the route (or an extension of it) exceeds the cap (the incumbent), and by
    dominance among routes of one AGV with the same task set and last task (see
    :func:`undominated`), so the MILP optimum is the true optimum whenever it is at most the cap.
    Without an incumbent (``f_cap`` infinite) only hard deadlines prune, and the model is built
    only when every ordered task list fits in ``max_columns`` (then it also proves infeasibility).
    Raises :class:`TooManyRoutes` past ``max_columns`` routes or the deadline.
    """

    def __init__(self, ci: CompiledInstance, f_cap: float, max_columns: int, deadline: float):
        if not math.isfinite(f_cap) and sum(math.perm(ci.num_tasks, k) for k in range(1, ci.num_tasks + 1)) \
                > max_columns:
            raise TooManyRoutes("no incumbent to prune routes with")
        self.ci = ci
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        n, m = ci.num_tasks, ci.num_agvs
        self.n, self.m = n, m
        arc = ArcModel(ci, f_cap, "bigm")  # only for its bounds: earliest completions, lower bounds
        min_c = np.array([arc.R.lower[arc.c[j]] for j in range(n)])
        self.H = arc.H
        due = np.asarray(ci.due, dtype=float)
        price = obj.alpha * np.asarray(ci.weight, dtype=float)
        priced = (con.deadlines == "soft") & np.isfinite(due) & (price > 0)
        hard = (con.deadlines == "hard") & np.isfinite(due)
        loaded = np.asarray(ci.loaded_dist, dtype=float)
        mc = obj.mean_completion / n
        # Per-task lower bounds of the route-separable part of F (summed over the tasks not yet routed).
        task_lb = mc * min_c + obj.distance * loaded + np.where(
            priced, price * np.maximum(0.0, min_c - np.where(priced, due, 0.0)) ** obj.k, 0.0)
        lb_all = float(task_lb.sum())
        tmax_lb = arc.tmax_lb
        cap = f_cap
        # Dominance slack per unit of T: what a shorter route can cost through the balance term.
        # (a = 1: mu zeta / m; a > 1 has no such constant, so only equal finish times compare.)
        if con.balance == "off" or con.mu == 0 and con.balance == "soft":
            kappa = 0.0
        elif con.balance == "soft" and con.a == 1:
            kappa = con.mu * con.zeta / m
        else:
            kappa = math.inf
        ret_on = con.return_to_start
        self.columns: list[tuple[int, tuple[int, ...], float, float]] = []  # (agv, route, T, cost)
        by_signature: dict[tuple, list[tuple[tuple[int, ...], float, float]]] = {}
        for a in range(m):
            ag = inst.agvs[a]
            sig = (ag.start, ag.speed, ag.available_at, ag.max_distance)
            if sig not in by_signature:
                by_signature[sig] = self._enumerate(
                    a, cap, task_lb, lb_all, tmax_lb, min_c, due, price, priced, hard, kappa, ret_on,
                    max_columns - len(self.columns), deadline)
            for route, T, cost in by_signature[sig]:
                self.columns.append((a, route, T, cost))
            if len(self.columns) > max_columns:
                raise TooManyRoutes(f"more than {max_columns} routes")

        R = Rows()
        self.R = R
        self.z = [R.binary(cost) for (_a, _r, _T, cost) in self.columns]
        self.index = {(a, r): k for k, (a, r, _T, _c) in enumerate(self.columns)}
        self.o = {a: R.binary() for a in range(m)}
        avail = np.asarray(ci.available_at, dtype=float)
        t_top = max([T for (_a, _r, T, _c) in self.columns] + [float(avail.max())])
        self.T = {a: R.var(float(avail[a]), t_top) for a in range(m)}
        self.Tmax = R.var(0.0, t_top, obj.makespan)
        self.powers: list[Power] = []
        self.g = None
        if con.balance == "soft" and con.mu > 0:
            self.g = ArcModel._power_cost(self, con.mu, con.a, t_top)
        cover: list[dict[int, float]] = [{} for _ in range(n)]
        per_agv: list[dict[int, float]] = [{self.o[a]: 1.0} for a in range(m)]
        finish: list[dict[int, float]] = [{self.T[a]: 1.0, self.o[a]: -float(avail[a])} for a in range(m)]
        for k, (a, route, T, _c) in enumerate(self.columns):
            for j in route:
                cover[j][self.z[k]] = 1.0
            per_agv[a][self.z[k]] = 1.0
            finish[a][self.z[k]] = -T
        for j in range(n):
            R.row(cover[j], 1.0, 1.0)
        for a in range(m):
            R.row(per_agv[a], 1.0, 1.0)
            R.row(finish[a], 0.0, 0.0)
            R.row({self.Tmax: 1.0, self.T[a]: -1.0}, 0.0, math.inf)
        balance_rows(R, con.balance, con.zeta, self.Tmax, [self.T[a] for a in range(m)], self.g)
        # Symmetry, as in the arc model: idle ones last, first tasks ascending along each class.
        self.twins = 0
        for a, b in twin_pairs(inst, m):
            self.twins += 1
            R.row({self.o[a]: 1.0, self.o[b]: -1.0}, -math.inf, 0.0)
            t = {self.o[b]: -(n + 1.0)}
            for k, (c, route, _T, _c) in enumerate(self.columns):
                if c == a:
                    t[self.z[k]] = route[0] + 1.0
                elif c == b:
                    t[self.z[k]] = -(route[0] + 1.0)
            R.row(t, -math.inf, -1.0)
        self.fixed = 0
        self.initial_cuts = initial_tangents(self.powers, R.upper)

    def _enumerate(self, a, cap, task_lb, lb_all, tmax_lb, min_c, due, price, priced, hard, kappa, ret_on,
                   max_columns, deadline):
        """Routes of AGV ``a`` that a plan costing at most ``cap`` may use (level by level)."""
        ci = self.ci
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        f = ci.fast
        n = self.n
        v = float(ci.speed[a])
        home = int(ci.agv_start[a])
        max_d = float(ci.max_distance[a])
        ranged = math.isfinite(max_d) and con.mu > 0
        mc = obj.mean_completion / n
        ret_t = [f.dist[int(ci.delivery[j])][home] / v if ret_on else 0.0 for j in range(n)]
        ret_d = [f.dist[int(ci.delivery[j])][home] if ret_on else 0.0 for j in range(n)]
        min_ret_t, min_ret_d = min(ret_t), min(ret_d)

        def over(d):
            return con.mu * max(0.0, d - max_d) ** con.a if ranged else 0.0

        out: list[tuple[tuple[int, ...], float, float]] = []
        # A label: (route, C_last, position, distance, separable cost so far, lb of the routed tasks, mask)
        level = [((), float(ci.available_at[a]), home, 0.0, 0.0, 0.0, 0)]
        while level:
            buckets: dict[tuple[int, int], list] = {}
            made = 0  # labels of the next length before dominance: bounded too (memory)
            for route, t, pos, dist, cost, lb_in, mask in level:
                if time.monotonic() > deadline:
                    raise TooManyRoutes("route enumeration ran out of time")
                for j in range(n):
                    if mask >> j & 1:
                        continue
                    _s, _pe, _ds, c, leg = serve(ci, a, t, pos, j)
                    tard = c - due[j] if c > due[j] else 0.0
                    if hard[j] and tard > HARD_TOLERANCE * max(1.0, float(due[j])):
                        continue
                    cost_j = cost + mc * c + obj.distance * leg + (price[j] * tard**obj.k if priced[j] else 0.0)
                    dist_j = dist + leg
                    lb_j = lb_in + task_lb[j]
                    rest = lb_all - lb_j
                    # Any extension: T >= c + shortest return, distance >= dist_j + shortest return.
                    if (cost_j + rest + obj.makespan * max(tmax_lb, c + min_ret_t) + obj.distance * min_ret_d
                            + over(dist_j + min_ret_d) > cap):
                        continue
                    label = (route + (j,), c, int(ci.delivery[j]), dist_j, cost_j, lb_j, mask | 1 << j)
                    buckets.setdefault((label[6], j), []).append(label)
                    made += 1
                    if made > 2 * max_columns:
                        raise TooManyRoutes(f"more than {2 * max_columns} route extensions of one length")
            level = []
            for labels in buckets.values():
                kept = undominated(labels, kappa, ranged)
                for label in kept:
                    route, c, _pos, dist, cost, lb_j, _mask = label
                    j = route[-1]
                    T = c + ret_t[j]
                    col_cost = cost + obj.distance * ret_d[j] + over(dist + ret_d[j])
                    if col_cost + (lb_all - lb_j) + obj.makespan * max(tmax_lb, T) <= cap:
                        out.append((route, T, col_cost))
                        if len(out) > max_columns:
                            raise TooManyRoutes(f"more than {max_columns} routes")
                    level.append(label)
                    if len(level) > max_columns:  # labels kept in memory, checked as they grow
                        raise TooManyRoutes(f"more than {max_columns} labels of {len(route)} tasks")
        return out

    @property
    def exact(self) -> bool:
        return all(pw.p == 1.0 for pw in self.powers)

    def tangent(self, pw: Power, t0: float) -> tuple[dict[int, float], float]:
        return ArcModel.tangent(self, pw, t0)

    def routes_from(self, col_value) -> tuple[tuple[int, ...], ...]:
        val = np.asarray(col_value)
        routes: list[tuple[int, ...]] = [() for _ in range(self.m)]
        for k, (a, route, _T, _c) in enumerate(self.columns):
            if val[self.z[k]] > 0.5:
                routes[a] = route
        return tuple(routes)

    def values_of(self, ev: Evaluation) -> np.ndarray | None:
        """A MILP point for an evaluated plan, or None when one of its routes is not a column."""
        R = self.R
        val = np.zeros(len(R.lower))
        for a, route in enumerate(ev.routes):
            if not route:
                val[self.o[a]] = 1.0
                continue
            k = self.index.get((a, tuple(route)))
            if k is None:
                return None
            val[self.z[k]] = 1.0
        for a in range(self.m):
            val[self.T[a]] = float(ev.agv_finish[a])
        val[self.Tmax] = float(ev.agv_finish.max())
        con = self.ci.instance.constraints
        if self.g is not None:
            val[self.g] = max(0.0, float(ev.agv_finish.max() - con.zeta * ev.agv_finish.mean()))
        for pw in self.powers:
            val[pw.q] = val[pw.t] ** pw.p
        return np.clip(val, R.lower, R.upper)

    def power_points(self, ev: Evaluation) -> list[tuple[Power, float]]:
        vals = self.values_of(ev)
        if vals is None:
            con = self.ci.instance.constraints
            g = max(0.0, float(ev.agv_finish.max() - con.zeta * ev.agv_finish.mean()))
            return [(pw, g) for pw in self.powers if pw.p != 1.0]
        return [(pw, float(vals[pw.t])) for pw in self.powers if pw.p != 1.0]


class TooManyRoutes(Exception):
    """Route enumeration would exceed its column or time budget (the arc model is used instead)."""


def undominated(labels: list, kappa: float, ranged: bool) -> list:
    """The labels (same AGV, task set and last task) that no other label dominates.

    Label ``y`` dominates ``x`` when it finishes no later, travels no farther (when distance can
    cost a range penalty) and its separable cost is lower by at least ``kappa`` per unit of finish
    time gained: every extension of ``y`` is then no worse than the same extension of ``x`` in any
    plan (delays only shrink along a route, tardiness grows at least as fast from a later time,
    and an earlier ``T_a`` raises the balance term by at most ``kappa`` per unit). Of equal labels
    the first in (finish, cost, route) order survives.
    """
    if len(labels) < 2:
        return labels
    labels = sorted(labels, key=lambda x: (x[1], x[4], x[0]))
    kept = []
    if ranged:
        for x in labels:
            if not any(y[1] <= x[1] and y[3] <= x[3] and
                       y[4] + (0.0 if y[1] == x[1] else kappa * (x[1] - y[1])) <= x[4] for y in kept):
                kept.append(x)
        return kept
    if math.isinf(kappa):
        last_c = None
        for x in labels:  # equal finish times only: the cheapest of each
            if x[1] != last_c:
                kept.append(x)
                last_c = x[1]
        return kept
    best = math.inf  # min over earlier labels of cost - kappa * finish
    for x in labels:
        val = x[4] - kappa * x[1]
        if best <= val:
            continue
        kept.append(x)
        best = val
    return kept
