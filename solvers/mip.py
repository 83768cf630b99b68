"""An exact MILP model solved by HiGHS (through highspy).

A second exact model, written independently of the CP-SAT one: a
three-index arc formulation in which ``x[a, i, j] = 1`` when AGV ``a`` serves
task ``j`` right after task ``i``, with a start arc ``y[a, j]`` (first task),
an end arc ``e[a, j]`` (last task) and ``o[a]`` (AGV ``a`` stays idle). The
timetable is the earliest one of spec section 3 *exactly*, through a time
flow: ``tau[a, i, j]`` carries ``C_i`` along the one arc that leaves task
``i`` (``lb(C_i) x <= tau <= ub(C_i) x``, ``sum of tau out of i = C_i``), so

- ``arr_j = sum_a y[a, j] (available_at_a + start travel) + sum tau[., i, j]
  + sum x[a, i, j] travel_a(i, j)``;
- ``S_j = max(arr_j, release_j)`` through a binary ``w_j`` choosing which of
  the two is active (dropped when no arrival can precede the release);
- ``C_j = S_j + pickup_service + loaded / speed + delivery_service``;
- ``T_a = sum_j tau[a, j, end] + return travel`` (``available_at`` if idle).

The big-M alternative (``timing="bigm"``: two-sided rows
``arr_j - C_i - travel = 0`` whenever the arc is used, each M the range of
the row from column bounds) solves small models faster; the time flow gives
a stronger LP. The default ``timing="auto"`` spends a quarter of the time on
the big-M model, then rebuilds with both row sets under the (better)
incumbent's cap for the rest (:data:`AUTO_PHASES`); the best bound of any
phase is kept, as each is a valid bound.

The route model (``timing="routes"``, :class:`_RouteModel`) is a second MILP: one binary per
(AGV, ordered route), costed by the evaluator's ``serve`` timing, with one route per AGV and
each task covered once, ``T_max`` and the balance term as rows. It needs an incumbent: routes
are enumerated by extension and dropped when a lower bound on ``F`` of any plan using them (or
an extension) exceeds the incumbent's cost, or when another route of the same AGV over the same
tasks ending at the same task dominates them (:func:`_undominated`); on the small instances this
leaves thousands of routes and an LP that is nearly integral. ``timing="auto"`` (the default)
tries it first and falls back to the arc phases when enumeration passes
:data:`MAX_ROUTE_COLUMNS` routes or :data:`ROUTE_ENUMERATION_SHARE` of the time.

Exactness matters because the soft balance term ``max(0, T_max - zeta *
T_avg)`` rewards a later ``T_avg``: a model that lets AGVs wait would find
schedules the evaluator does not accept. Subtours through zero-time arcs are
excluded by Miller-Tucker-Zemlin order variables (along any other arc the
completion time strictly grows).

Strengthening, none of which cuts off a plan at most as costly as the
incumbent: the incumbent is the rule plan improved by the project's local search
(:func:`solvers.local_search.improve`, the ``ls`` solver's search, capped at
:data:`DESCENT_BATCHES` batches so it ends by itself), put in the symmetry rows' AGV order (:func:`_canonical`) so that
HiGHS accepts it as a start; since every term of ``F`` is
non-negative, no term of a plan at most as costly can exceed ``F_inc`` minus
the lower bounds of the other terms, which caps ``T_max``, every ``C_j``
(through its tardiness or the mean completion) and the penalty arguments; earliest
completions are propagated, and arcs that cannot meet the cap or a hard due
time are fixed to 0; busy-time cuts (``T_a`` at least the AGV's travel and
service time), parallel-machine capacity cuts on the completions separated
at the root LP (:meth:`_Model.capacity_cut`), no 2-cycles, and symmetry
breaking among interchangeable AGVs (same start, speed, availability and
range: idle ones last, first tasks in increasing order).

The objective is ``F`` of spec section 4. The linear terms (makespan, mean
completion, distance, tardiness with ``k = 1``, balance and range penalties
with ``a = 1``) are exact. A convex power ``t^p`` (tardiness with ``k > 1``,
penalties with ``a > 1``) is not expressible in a MILP (HiGHS has no MIQP):
it is replaced by the maximum of tangent lines (an outer approximation, so
every MILP bound is a valid lower bound on the true optimum): tangents at 0,
on a geometric grid and at the incumbent's values, refined adaptively: after
each solve to optimality the plan found is scored by the evaluator and
tangents are added at its exact values. The loop stops when the evaluator's
objective of the best plan meets the MILP's proven bound (then it is
optimal) or when time runs out (then it is ``feasible``, with the best
bound). It converges in finitely many rounds, since a plan met twice is
priced exactly the second time. ``stats["approximation"]`` says which model
was solved.

Statuses: ``optimal`` only when HiGHS proves optimality with gap 0 and the
evaluator's objective of the plan meets the bound (within
:data:`OPTIMALITY_TOLERANCE`); ``infeasible`` only when HiGHS proves the
(exact) hard-constraint system infeasible and no valid plan is known;
otherwise ``feasible`` with the best plan, or the rule plan when nothing
valid is found in time (``unknown``: it breaks a hard constraint). The bound
is the MILP's dual bound minus :data:`OPTIMALITY_TOLERANCE` (relative); the route model's
bound is one too, since the only routes it leaves out belong to plans costlier than a known
plan (or are dominated by a route that does at least as well in every plan).
``budget.workers`` sets HiGHS ``threads``, the seed its ``random_seed``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.errors import SolverRefusedError
from hybrid_sched.evaluator import HARD_TOLERANCE, Evaluation, evaluate, serve
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget
from solvers.local_search import improve
from solvers.rule import dispatch_shortest_first

log = logging.getLogger(__name__)

MIP_FEASIBILITY_TOLERANCE = 1e-9
"""HiGHS ``mip_feasibility_tolerance`` (tight, because big-M rows amplify integrality slack)."""

OPTIMALITY_TOLERANCE = 1e-6
"""Relative (and absolute, below 1) gap between the evaluator's objective and the MILP bound
accepted as "met"; also what is subtracted from the MILP bound before it is reported."""

ARC_TIMINGS = ("bigm", "flow", "both")
"""How arrival and finish times are tied to the arcs: two-sided big-M rows with bounds-derived
Ms, the time flow ``tau`` (a stronger LP, slower nodes), or both sets of rows."""

TIMINGS = ARC_TIMINGS + ("routes",)
"""The models: the arc model with one of :data:`ARC_TIMINGS`, or ``"routes"``, the
set-partitioning model over enumerated routes (:class:`_RouteModel`)."""

MAX_ROUTE_COLUMNS = 400_000
ROUTE_ENUMERATION_SHARE = 0.5
"""The route model is given up (for the arc model) past MAX_ROUTE_COLUMNS routes or when
enumerating them takes more than ROUTE_ENUMERATION_SHARE of the time left."""

AUTO_PHASES = (("bigm", 0.25), ("both", 0.75))
"""``timing="auto"``: big-M first (fast proofs, good plans), then, with the cap of the better
incumbent, both row sets for the rest of the time (stronger bounds)."""

TIME_MARGIN_S = 0.05
"""Seconds kept back from the budget for extraction and evaluation."""

TANGENT_RATIO = 2.0**0.5
TANGENT_RANGE = 2.0**-14
"""Initial tangents of each convex power: at 0 and on a geometric grid (ratio TANGENT_RATIO)
from TANGENT_RANGE times the term's largest possible argument up to it."""

MAX_ARCS = 200_000
"""Largest number of arc variables ``num_agvs * num_tasks**2`` the solver accepts (beyond it
building the model alone outlasts any sensible budget; use cpsat or routing)."""

MAX_DESCENT_S = 5.0
DESCENT_SHARE = 0.05
DESCENT_BATCHES = 200
"""The incumbent search (:func:`solvers.local_search.improve`) gets at most MAX_DESCENT_S seconds,
DESCENT_SHARE of the budget and DESCENT_BATCHES scored batches of moves (so that, with a huge
time limit, it still ends by itself and the same seed gives the same incumbent)."""

CAPACITY_ROUNDS = 20
"""Rounds of capacity-cut separation on the LP relaxation before the MILP search (0: none)."""


@contextlib.contextmanager
def _stdout_to_stderr():
    """Route file descriptor 1 to 2: highspy prints a banner on stdout when a Highs is made."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (e.g. captured): nothing to protect
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@dataclass
class _Rows:
    """A sparse LP under construction: columns with bounds, costs and types; rows as triplets."""

    lower: list[float] = field(default_factory=list)
    upper: list[float] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    integer: list[bool] = field(default_factory=list)
    row_lower: list[float] = field(default_factory=list)
    row_upper: list[float] = field(default_factory=list)
    row_start: list[int] = field(default_factory=lambda: [0])
    row_index: list[int] = field(default_factory=list)
    row_value: list[float] = field(default_factory=list)

    def var(self, lb: float, ub: float, cost: float = 0.0, integer: bool = False) -> int:
        self.lower.append(lb)
        self.upper.append(ub)
        self.cost.append(cost)
        self.integer.append(integer)
        return len(self.lower) - 1

    def binary(self, cost: float = 0.0) -> int:
        return self.var(0.0, 1.0, cost, True)

    def row(self, terms: dict[int, float], lb: float, ub: float) -> None:
        for col, val in terms.items():
            if val != 0.0:
                self.row_index.append(col)
                self.row_value.append(float(val))
        self.row_start.append(len(self.row_index))
        self.row_lower.append(lb)
        self.row_upper.append(ub)


def _add(terms: dict[int, float], col: int, val: float) -> None:
    terms[col] = terms.get(col, 0.0) + val


def _initial_tangents(powers, upper) -> list:
    """Tangent points of every convex power term (``0``, then geometric from ``TANGENT_RANGE * top``).

    Appends the points to each term's ``points`` and returns the ``(term, point)`` cuts.
    """
    cuts = []
    for pw in powers:
        if pw.p != 1.0:
            top = upper[pw.t]
            points = [0.0]
            if top > 0:
                p = top * TANGENT_RANGE
                while p < top:
                    points.append(p)
                    p *= TANGENT_RATIO
                points.append(top)
            for point in points:
                pw.points.append(point)
                cuts.append((pw, point))
    return cuts


@dataclass
class _Power:
    """A convex cost ``q >= t^p`` kept as tangent lines: cost column ``q`` of argument column ``t``."""

    t: int
    q: int
    p: float
    points: list[float] = field(default_factory=list)


class _Model:
    """The arc MILP of one instance (columns, rows, and the maps back to the plan)."""

    def __init__(self, ci: CompiledInstance, f_cap: float = math.inf, timing: str = "bigm"):
        if timing not in ARC_TIMINGS:
            raise ValueError(f"mip: timing={timing!r}, expected one of {ARC_TIMINGS}")
        self.ci = ci
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        n, m = ci.num_tasks, ci.num_agvs
        self.n, self.m = n, m
        D = np.asarray(ci.dist, dtype=float)
        v = np.asarray(ci.speed, dtype=float)
        avail = np.asarray(ci.available_at, dtype=float)
        rel = np.asarray(ci.release, dtype=float)
        ps, dsv = np.asarray(ci.pickup_service), np.asarray(ci.delivery_service)
        loaded = np.asarray(ci.loaded_dist, dtype=float)
        P, Q, S0 = ci.pickup, ci.delivery, ci.agv_start
        self.rel = rel
        ret_on = con.return_to_start

        # -- data: travel times and lengths --------------------------------------
        start_len = D[S0][:, P]                    # [a, j] start -> pickup j
        arc_len = D[Q][:, P]                       # [i, j] delivery i -> pickup j
        ret_len = D[Q][:, S0].T if ret_on else np.zeros((m, n))  # [a, j] delivery j -> start a
        self.start_len, self.arc_len, self.ret_len = start_len, arc_len, ret_len
        self.loaded = loaded
        dur = ps + dsv                             # services per task
        # Horizon: no task of any plan completes later under the earliest timetable.
        origin = np.concatenate([D[S0][:, P], D[Q][:, P]], axis=0).max(axis=0)
        H = max(float(avail.max()), float(rel.max())) + float(((origin + loaded) / v.min() + dur).sum())
        Tcap = H + (float(ret_len.max() / v.min()) if ret_on else 0.0)
        # Earliest possible completion (any AGV, fastest speed) and arrival at each pickup,
        # propagated to a fixpoint: an arrival comes from a start or after some other task.
        min_c = rel + dur + loaded / v.max()
        lb_arr = np.empty(n)
        via_start = (avail[:, None] + start_len / v[:, None]).min(axis=0)
        off_diag = ~np.eye(n, dtype=bool)
        for _ in range(n + 1):
            via_task = np.where(off_diag, min_c[:, None] + arc_len / v.max(), math.inf).min(axis=0)
            lb_arr = np.minimum(via_start, via_task)
            new = np.maximum(min_c, np.maximum(rel, lb_arr) + dur + loaded / v.max())
            if np.array_equal(new, min_c):
                break
            min_c = new

        # Objective budget: a plan costing at most f_cap (a known plan's F, plus a tolerance)
        # spends on any one term at most f_cap minus the lower bounds of all the other terms
        # (every term of F is >= 0). This caps T_max, each C_j (through its tardiness or the
        # mean completion) and the penalty arguments; it cuts off only costlier plans.
        price = obj.alpha * np.asarray(ci.weight, dtype=float)
        due = np.asarray(ci.due, dtype=float)
        priced_due = (con.deadlines == "soft") & np.isfinite(due) & (price > 0)
        j_lb = np.where(priced_due, price * np.maximum(0.0, min_c - np.where(priced_due, due, 0.0)) ** obj.k, 0.0)
        tmax_lb = max(float(avail.max()), float((min_c + (ret_len / v[:, None]).min(axis=0)).max()))
        mc_lb = obj.mean_completion / n * float(min_c.sum())
        self.tmax_lb = tmax_lb
        self.lb_total = obj.makespan * tmax_lb + mc_lb + obj.distance * float(loaded.sum()) + float(j_lb.sum())
        spare = max(0.0, f_cap - self.lb_total) if math.isfinite(f_cap) else math.inf
        if obj.makespan > 0:
            H = min(H, tmax_lb + spare / obj.makespan)
            Tcap = min(Tcap, tmax_lb + spare / obj.makespan)
        self.H = H
        c_cap = np.full(n, H)
        for j in np.flatnonzero(priced_due).tolist():
            c_cap[j] = min(c_cap[j], due[j] + ((spare + j_lb[j]) / price[j]) ** (1.0 / obj.k))
        if obj.mean_completion > 0:
            c_cap = np.minimum(c_cap, (spare + mc_lb) * n / obj.mean_completion - (min_c.sum() - min_c))
        pen_cap = (spare / con.mu) ** (1.0 / con.a) if con.mu > 0 else math.inf

        R = _Rows()
        self.R = R
        # -- variables -----------------------------------------------------------
        # Distance costs sit on the arcs: distance weight times the arc's length.
        dw = obj.distance
        self.y = {(a, j): R.binary(dw * (start_len[a, j] + loaded[j])) for a in range(m) for j in range(n)}
        self.x = {(a, i, j): R.binary(dw * (arc_len[i, j] + loaded[j]))
                  for a in range(m) for i in range(n) for j in range(n) if i != j}
        self.e = {(a, j): R.binary(dw * ret_len[a, j]) for a in range(m) for j in range(n)}
        self.o = {a: R.binary() for a in range(m)}
        self.u = {j: R.var(1.0, float(n)) for j in range(n)}            # MTZ position
        self.arr = {j: R.var(float(lb_arr[j]), H) for j in range(n)}    # arrival at the pickup
        self.s = {j: R.var(float(rel[j]), H) for j in range(n)}         # pickup start
        # Completion; hard deadlines are the columns' upper bounds. Mean completion is priced here.
        mc = obj.mean_completion / n
        self.c = {}
        for j in range(n):
            ub = float(c_cap[j])
            if con.deadlines == "hard" and math.isfinite(ci.due[j]):
                ub = min(ub, float(ci.due[j]))
            self.c[j] = R.var(float(min_c[j]), ub, mc)
        self.w = {j: R.binary() for j in range(n) if rel[j] > lb_arr[j]}  # release binds
        # Arcs that would complete a task after its latest possible completion are fixed to 0.
        slack = 1e-9 * max(1.0, H)
        self.fixed = 0
        for a in range(m):
            for j in range(n):
                c_last = R.upper[self.c[j]] + slack
                first = max(rel[j], avail[a] + start_len[a, j] / v[a]) + dur[j] + loaded[j] / v[a]
                if first > c_last:
                    R.upper[self.y[a, j]] = 0.0
                    self.fixed += 1
                if min_c[j] + ret_len[a, j] / v[a] > Tcap + slack:
                    R.upper[self.e[a, j]] = 0.0
                    self.fixed += 1
                for i in range(n):
                    if i != j and max(rel[j], min_c[i] + arc_len[i, j] / v[a]) + dur[j] + loaded[j] / v[a] > c_last:
                        R.upper[self.x[a, i, j]] = 0.0
                        self.fixed += 1
        self.T = {a: R.var(float(avail[a]), Tcap) for a in range(m)}
        self.Tmax = R.var(0.0, Tcap, obj.makespan)

        self.powers: list[_Power] = []
        self.tard: dict[int, int] = {}
        if con.deadlines == "soft":
            for j in range(n):
                if priced_due[j]:
                    top = R.upper[self.c[j]] - float(due[j])
                    self.tard[j] = self._power_cost(float(price[j]), obj.k, top)
        self.g = None
        mu = con.mu
        if con.balance == "soft" and mu > 0:
            self.g = self._power_cost(mu, con.a, min(Tcap, pen_cap))
        self.over: dict[int, int] = {}
        if mu > 0:
            for a in range(m):
                if math.isfinite(ci.max_distance[a]):
                    most = float(start_len.max() + arc_len.max() * n + loaded.sum() + ret_len.max())
                    top = min(max(0.0, most - float(ci.max_distance[a])), pen_cap)
                    self.over[a] = self._power_cost(mu, con.a, top)

        # -- constraints -----------------------------------------------------------
        # Every task has exactly one predecessor (a start or a task) and one successor.
        for j in range(n):
            into = {self.y[a, j]: 1.0 for a in range(m)}
            out = {self.e[a, j]: 1.0 for a in range(m)}
            for a in range(m):
                for i in range(n):
                    if i != j:
                        into[self.x[a, i, j]] = 1.0
                        out[self.x[a, j, i]] = 1.0
            R.row(into, 1.0, 1.0)
            R.row(out, 1.0, 1.0)
        # Flow conservation per AGV: the task is entered and left by the same AGV.
        for a in range(m):
            for j in range(n):
                t = {self.y[a, j]: 1.0, self.e[a, j]: -1.0}
                for i in range(n):
                    if i != j:
                        t[self.x[a, i, j]] = 1.0
                        t[self.x[a, j, i]] = -1.0
                R.row(t, 0.0, 0.0)
        # Each AGV leaves its start once: to a first task or straight to its end (idle).
        for a in range(m):
            t = {self.y[a, j]: 1.0 for j in range(n)}
            t[self.o[a]] = 1.0
            R.row(t, 1.0, 1.0)
        # MTZ: u_j >= u_i + 1 when j follows i on any AGV (no detached cycles). Only arcs
        # that take no time need it: along any other arc the completion time strictly grows.
        for i in range(n):
            for j in range(n):
                if i != j and arc_len[i, j] + loaded[j] + dur[j] <= 0:
                    t = {self.u[i]: 1.0, self.u[j]: -1.0}
                    for a in range(m):
                        t[self.x[a, i, j]] = float(n)
                    R.row(t, -math.inf, n - 1.0)
        self.tau, self.tau_end = {}, {}
        if timing in ("bigm", "both"):
            # Arrival from the start: arr_j = available_at + start travel when y[a, j] = 1.
            for a in range(m):
                for j in range(n):
                    self._eq_if(self.arr[j], {}, float(avail[a] + start_len[a, j] / v[a]), {self.y[a, j]: 1.0})
            # Arrival after a task: arr_j = C_i + travel_a(i, j) when some x[a, i, j] = 1.
            for i in range(n):
                for j in range(n):
                    if i != j:
                        travel = {self.x[a, i, j]: -float(arc_len[i, j] / v[a]) for a in range(m)}
                        travel[self.c[i]] = -1.0
                        self._eq_if(self.arr[j], travel, 0.0, {self.x[a, i, j]: 1.0 for a in range(m)})
            # Valid cut: arrival after the earliest completion of the predecessor.
            for j in range(n):
                t = {self.arr[j]: 1.0}
                for a in range(m):
                    _add(t, self.y[a, j], -float(avail[a] + start_len[a, j] / v[a]))
                    for i in range(n):
                        if i != j:
                            _add(t, self.x[a, i, j], -float(min_c[i] + arc_len[i, j] / v[a]))
                R.row(t, 0.0, math.inf)
        if timing in ("flow", "both"):
            # Time flow: tau[a, i, k] carries C_i along the arc leaving task i (0 on the other arcs),
            # so arrivals and finish times are exact linear sums (stronger than big-M rows).
            self.tau = {}
            for (a, i, k), col in self.x.items():
                self.tau[a, i, k] = R.var(0.0, R.upper[self.c[i]] if R.upper[col] > 0 else 0.0)
            self.tau_end = {(a, j): R.var(0.0, R.upper[self.c[j]] if R.upper[self.e[a, j]] > 0 else 0.0)
                            for a in range(m) for j in range(n)}
            for (a, i, k), col in self.x.items():
                self._link(self.tau[a, i, k], col, i)
            for (a, j), col in self.e.items():
                self._link(self.tau_end[a, j], col, j)
            # C_i leaves task i on its one outgoing arc.
            for i in range(n):
                t = {self.c[i]: -1.0}
                for a in range(m):
                    t[self.tau_end[a, i]] = 1.0
                    for k in range(n):
                        if k != i:
                            t[self.tau[a, i, k]] = 1.0
                R.row(t, 0.0, 0.0)
            # Arrival: from the start at available_at + travel, or C_i + travel_a(i, j).
            for j in range(n):
                t = {self.arr[j]: 1.0}
                for a in range(m):
                    _add(t, self.y[a, j], -float(avail[a] + start_len[a, j] / v[a]))
                    for i in range(n):
                        if i != j:
                            _add(t, self.tau[a, i, j], -1.0)
                            _add(t, self.x[a, i, j], -float(arc_len[i, j] / v[a]))
                R.row(t, 0.0, 0.0)
        # Pickup start S_j = max(arr_j, release_j): S_j >= both, and <= the one w_j picks.
        for j in range(n):
            if j in self.w:
                R.row({self.s[j]: 1.0, self.arr[j]: -1.0}, 0.0, math.inf)
                R.row({self.s[j]: 1.0, self.arr[j]: -1.0, self.w[j]: -float(rel[j] - lb_arr[j])}, -math.inf, 0.0)
                R.row({self.s[j]: 1.0, self.w[j]: float(H - rel[j])}, -math.inf, H)
            else:
                R.row({self.s[j]: 1.0, self.arr[j]: -1.0}, 0.0, 0.0)
        # Completion: services plus the loaded leg at the speed of the AGV that serves j.
        for j in range(n):
            t = {self.c[j]: 1.0, self.s[j]: -1.0}
            for a in range(m):
                lt = float(loaded[j] / v[a])
                _add(t, self.y[a, j], -lt)
                for i in range(n):
                    if i != j:
                        _add(t, self.x[a, i, j], -lt)
            R.row(t, float(dur[j]), float(dur[j]))
        # Finish time: T_a = C_last + return travel, or available_at when idle.
        for a in range(m):
            if timing in ("bigm", "both"):
                for j in range(n):
                    self._eq_if(self.T[a], {self.c[j]: -1.0}, float(ret_len[a, j] / v[a]), {self.e[a, j]: 1.0})
                R.row({self.T[a]: 1.0, self.o[a]: Tcap - float(avail[a])}, -math.inf, Tcap)
                t = {self.T[a]: 1.0}
                for j in range(n):
                    _add(t, self.e[a, j], -float(min_c[j] + ret_len[a, j] / v[a]))
                R.row(t, 0.0, math.inf)
            if timing in ("flow", "both"):
                t = {self.T[a]: 1.0, self.o[a]: -float(avail[a])}
                for j in range(n):
                    t[self.tau_end[a, j]] = -1.0
                    t[self.e[a, j]] = -float(ret_len[a, j] / v[a])
                R.row(t, 0.0, 0.0)
            R.row({self.Tmax: 1.0, self.T[a]: -1.0}, 0.0, math.inf)
        # Valid cut (tightens the LP): every AGV is busy at least its travel and service time.
        for a in range(m):
            t = {self.T[a]: 1.0}
            for j in range(n):
                work = float((loaded[j] / v[a]) + dur[j])
                _add(t, self.y[a, j], -(start_len[a, j] / v[a] + work))
                _add(t, self.e[a, j], -float(ret_len[a, j] / v[a]))
                for i in range(n):
                    if i != j:
                        _add(t, self.x[a, i, j], -(arc_len[i, j] / v[a] + work))
            R.row(t, float(avail[a]), math.inf)
            t = {self.T[a]: 1.0}
            for j in range(n):
                _add(t, self.e[a, j], -float(min_c[j] + ret_len[a, j] / v[a]))
            R.row(t, 0.0, math.inf)
        # No 2-cycles (implied by the times, but not in the LP relaxation).
        for i in range(n):
            for j in range(i + 1, n):
                R.row({self.x[a, k, l]: 1.0 for a in range(m) for k, l in ((i, j), (j, i))}, -math.inf, 1.0)
        # Symmetry: along each class of interchangeable AGVs (each to the next alike one in instance
        # order), idle ones come last and first tasks ascend.
        self.twins = 0
        for a in range(m - 1):
            b = next((b for b in range(a + 1, m) if _interchangeable(inst, a, b)), None)
            if b is None:
                continue
            self.twins += 1
            R.row({self.o[a]: 1.0, self.o[b]: -1.0}, -math.inf, 0.0)
            t = {self.o[b]: -(n + 1.0)}
            for j in range(n):
                t[self.y[a, j]] = j + 1.0
                t[self.y[b, j]] = -(j + 1.0)
            R.row(t, -math.inf, -1.0)
        # Balance: T_max - zeta * T_avg, as a hard row or priced through g >= it.
        if con.balance != "off":
            t = {self.Tmax: 1.0}
            for a in range(m):
                t[self.T[a]] = -con.zeta / m
            if con.balance == "hard":
                R.row(t, -math.inf, 0.0)
            elif self.g is not None:
                t[self.g] = -1.0
                R.row(t, -math.inf, 0.0)
        # Tardiness: tard_j >= C_j - due_j (hard deadlines are the columns' upper bounds).
        for j, col in self.tard.items():
            R.row({col: 1.0, self.c[j]: -1.0}, -float(ci.due[j]), math.inf)
        # Range: over_a >= distance_a - max_distance_a.
        for a, col in self.over.items():
            t = {col: 1.0}
            for j in range(n):
                _add(t, self.y[a, j], -float(start_len[a, j] + loaded[j]))
                _add(t, self.e[a, j], -float(ret_len[a, j]))
                for i in range(n):
                    if i != j:
                        _add(t, self.x[a, i, j], -float(arc_len[i, j] + loaded[j]))
            R.row(t, -float(ci.max_distance[a]), math.inf)

        # Capacity cuts (see capacity_cut): each task occupies an AGV at least p_j, from r_j on.
        into = np.where(off_diag, arc_len, math.inf).min(axis=0) / v.max() if n > 1 else np.full(n, math.inf)
        into = np.minimum(into, (start_len / v[:, None]).min(axis=0))
        self.occupy = dur + loaded / v.max() + into
        self.occupy_from = np.maximum(float(avail.min()), rel - into)

        # Initial tangents on every convex power (exact already when p == 1).
        self.initial_cuts = _initial_tangents(self.powers, self.R.upper)

    def capacity_cut(self, tasks) -> tuple[dict[int, float], float]:
        """Parallel-machine capacity row ``sum_S p_j C_j >= p(S) r(S) + (p(S)^2 / m + sum_S p_j^2) / 2``.

        Every AGV holds task ``j`` during ``[C_j - p_j, C_j]`` at least, with ``p_j`` the services,
        the loaded leg at the top speed and the shortest empty leg into ``j`` (from any start or
        delivery); these intervals are disjoint on one AGV and start no earlier than ``r_j``
        (availability, or the release minus that empty leg). On one AGV the jobs of ``S`` then
        satisfy Queyranne's inequality shifted to ``r(S) = min r_j``; summed over the AGVs with
        ``sum_a p(S_a)^2 >= p(S)^2 / m`` it gives this row, valid for every plan.
        """
        S = np.asarray(list(tasks), dtype=int)
        p = self.occupy[S]
        total = float(p.sum())
        rhs = total * float(self.occupy_from[S].min()) + 0.5 * (total**2 / self.m + float((p**2).sum()))
        return {self.c[int(j)]: float(self.occupy[j]) for j in S}, rhs

    def violated_capacity_cuts(self, col_value, seen: set) -> list[tuple[dict[int, float], float]]:
        """Capacity rows violated by an LP point: prefixes of its tasks in three completion orders."""
        val = np.asarray(col_value)
        c = np.array([val[self.c[j]] for j in range(self.n)])
        cuts = []
        for key in (c, c - self.occupy / 2, c - self.occupy):
            order = np.argsort(key, kind="stable")
            for size in range(2, self.n + 1):
                S = frozenset(order[:size].tolist())
                if S in seen:
                    continue
                terms, rhs = self.capacity_cut(S)
                lhs = sum(coef * val[col] for col, coef in terms.items())
                if lhs < rhs - 1e-6 * max(1.0, abs(rhs)):
                    seen.add(S)
                    cuts.append((terms, rhs))
        return cuts

    @property
    def exact(self) -> bool:
        """True when no convex power needs tangents (the MILP is the problem itself)."""
        return all(pw.p == 1.0 for pw in self.powers)

    def _power_cost(self, price: float, p: float, top: float) -> int:
        """Column ``t >= 0`` whose cost is ``price * t^p``; returns the argument column."""
        t = self.R.var(0.0, max(top, 0.0), price if p == 1.0 else 0.0)
        if p != 1.0:
            q = self.R.var(0.0, math.inf, price)
            self.powers.append(_Power(t, q, p))
        return t

    def _eq_if(self, lhs: int, rest: dict[int, float], const: float, ind: dict[int, float]) -> None:
        """Rows making ``lhs + rest == const`` whenever the indicator sum ``ind`` is 1 (big-M)."""
        t = dict(rest)
        _add(t, lhs, 1.0)
        # The big-Ms are the range of the left side when the indicator is 0, from column bounds.
        lo_sum = hi_sum = 0.0
        for col, val in t.items():
            if col in ind:
                continue
            lb, ub = self.R.lower[col], self.R.upper[col]
            lo_sum += val * (lb if val > 0 else ub)
            hi_sum += val * (ub if val > 0 else lb)
        m_lo = max(0.0, const - lo_sum)
        m_hi = max(0.0, hi_sum - const)
        lo = dict(t)
        hi = dict(t)
        for col, val in ind.items():
            _add(lo, col, -m_lo * val)
            _add(hi, col, m_hi * val)
        self.R.row(lo, const - m_lo, math.inf)
        self.R.row(hi, -math.inf, const + m_hi)

    def _link(self, tau: int, arc: int, task: int) -> None:
        """``lb(C_task) * arc <= tau <= ub(C_task) * arc``: tau is C_task on the arc used, else 0."""
        R = self.R
        R.row({tau: 1.0, arc: -R.upper[self.c[task]]}, -math.inf, 0.0)
        R.row({tau: 1.0, arc: -R.lower[self.c[task]]}, 0.0, math.inf)

    def tangent(self, pw: _Power, t0: float) -> tuple[dict[int, float], float]:
        """The tangent of ``t^p`` at ``t0`` as ``q - p t0^(p-1) t >= -(p-1) t0^p``."""
        slope = pw.p * t0 ** (pw.p - 1.0) if t0 > 0 else 0.0
        return {pw.q: 1.0, pw.t: -slope}, -(pw.p - 1.0) * t0**pw.p

    # -- plans in and out ---------------------------------------------------------
    def routes_from(self, col_value) -> tuple[tuple[int, ...], ...]:
        """Follow the start, task and end arcs of each AGV in a MILP solution."""
        val = np.asarray(col_value)
        routes = []
        for a in range(self.m):
            route: list[int] = []
            nxt = [j for j in range(self.n) if val[self.y[a, j]] > 0.5]
            while nxt and len(route) <= self.n:
                j = nxt[0]
                route.append(j)
                nxt = [k for k in range(self.n) if k != j and val[self.x[a, j, k]] > 0.5]
            routes.append(tuple(route))
        return tuple(routes)

    def values_of(self, ev: Evaluation) -> np.ndarray:
        """A full MILP solution for an evaluated plan (for the warm start)."""
        ci, R = self.ci, self.R
        val = np.zeros(len(R.lower))
        v = np.asarray(ci.speed)
        for a, route in enumerate(ev.routes):
            if not route:
                val[self.o[a]] = 1.0
                continue
            val[self.y[a, route[0]]] = 1.0
            val[self.e[a, route[-1]]] = 1.0
            if self.tau_end:
                val[self.tau_end[a, route[-1]]] = float(ev.completion[route[-1]])
            prev_c = float(ci.available_at[a])
            for pos, j in enumerate(route):
                if pos:
                    i = route[pos - 1]
                    val[self.x[a, i, j]] = 1.0
                    if self.tau:
                        val[self.tau[a, i, j]] = float(ev.completion[i])
                    arr = float(ev.completion[i]) + self.arc_len[i, j] / v[a]
                else:
                    arr = prev_c + self.start_len[a, j] / v[a]
                val[self.u[j]] = pos + 1.0
                val[self.arr[j]] = arr
                val[self.s[j]] = float(ev.pickup_start[j])
                val[self.c[j]] = float(ev.completion[j])
                if j in self.w:
                    val[self.w[j]] = 1.0 if self.rel[j] > arr else 0.0
        for a in range(self.m):
            val[self.T[a]] = float(ev.agv_finish[a])
        val[self.Tmax] = float(ev.agv_finish.max())
        for j, col in self.tard.items():
            val[col] = float(ev.tardiness[j])
        con = ci.instance.constraints
        if self.g is not None:
            val[self.g] = max(0.0, float(ev.agv_finish.max() - con.zeta * ev.agv_finish.mean()))
        for a, col in self.over.items():
            val[col] = max(0.0, float(ev.agv_distance[a] - ci.max_distance[a]))
        for pw in self.powers:
            val[pw.q] = val[pw.t] ** pw.p
        return np.clip(val, R.lower, R.upper)

    def power_points(self, ev: Evaluation) -> list[tuple[_Power, float]]:
        """Where the evaluator puts each power's argument for a plan (the new tangent points)."""
        vals = self.values_of(ev)
        return [(pw, float(vals[pw.t])) for pw in self.powers if pw.p != 1.0]



class _RouteModel:
    """Set-partitioning MILP over enumerated routes (``timing="routes"``); same interface as :class:`_Model`.

    Column ``z[a, r] = 1`` when AGV ``a`` drives route ``r`` (an ordered task list), timed by the
    evaluator's :func:`~hybrid_sched.evaluator.serve`; its cost is the route's own part of ``F``
    (tardiness, mean-completion share, distance, range penalty), exact for every ``k`` and ``a``.
    ``T_a = sum_r T(r) z[a, r] + available_at_a o_a``, ``T_max >= T_a``, and the balance row as in
    the arc model. Routes are enumerated by extension, pruned when a lower bound on ``F`` of any
    plan containing the route (or an extension of it) exceeds the cap (the incumbent), and by
    dominance among routes of one AGV with the same task set and last task (see
    :func:`_undominated`), so the MILP optimum is the true optimum whenever it is at most the cap.
    Without an incumbent (``f_cap`` infinite) only hard deadlines prune, and the model is built
    only when every ordered task list fits in ``max_columns`` (then it also proves infeasibility).
    Raises :class:`_TooManyRoutes` past ``max_columns`` routes or the deadline.
    """

    def __init__(self, ci: CompiledInstance, f_cap: float, max_columns: int, deadline: float):
        if not math.isfinite(f_cap) and sum(math.perm(ci.num_tasks, k) for k in range(1, ci.num_tasks + 1)) \
                > max_columns:
            raise _TooManyRoutes("no incumbent to prune routes with")
        self.ci = ci
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        n, m = ci.num_tasks, ci.num_agvs
        self.n, self.m = n, m
        arc = _Model(ci, f_cap, "bigm")  # only for its bounds: earliest completions, lower bounds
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
                raise _TooManyRoutes(f"more than {max_columns} routes")

        R = _Rows()
        self.R = R
        self.z = [R.binary(cost) for (_a, _r, _T, cost) in self.columns]
        self.index = {(a, r): k for k, (a, r, _T, _c) in enumerate(self.columns)}
        self.o = {a: R.binary() for a in range(m)}
        avail = np.asarray(ci.available_at, dtype=float)
        t_top = max([T for (_a, _r, T, _c) in self.columns] + [float(avail.max())])
        self.T = {a: R.var(float(avail[a]), t_top) for a in range(m)}
        self.Tmax = R.var(0.0, t_top, obj.makespan)
        self.powers: list[_Power] = []
        self.g = None
        if con.balance == "soft" and con.mu > 0:
            self.g = _Model._power_cost(self, con.mu, con.a, t_top)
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
        if con.balance != "off":
            t = {self.Tmax: 1.0}
            for a in range(m):
                t[self.T[a]] = -con.zeta / m
            if con.balance == "hard":
                R.row(t, -math.inf, 0.0)
            elif self.g is not None:
                t[self.g] = -1.0
                R.row(t, -math.inf, 0.0)
        # Symmetry, as in the arc model: idle ones last, first tasks ascending along each class.
        self.twins = 0
        for a in range(m - 1):
            b = next((b for b in range(a + 1, m) if _interchangeable(inst, a, b)), None)
            if b is None:
                continue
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
        self.initial_cuts = _initial_tangents(self.powers, R.upper)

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
                    raise _TooManyRoutes("route enumeration ran out of time")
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
                        raise _TooManyRoutes(f"more than {2 * max_columns} route extensions of one length")
            level = []
            for labels in buckets.values():
                kept = _undominated(labels, kappa, ranged)
                for label in kept:
                    route, c, _pos, dist, cost, lb_j, _mask = label
                    j = route[-1]
                    T = c + ret_t[j]
                    col_cost = cost + obj.distance * ret_d[j] + over(dist + ret_d[j])
                    if col_cost + (lb_all - lb_j) + obj.makespan * max(tmax_lb, T) <= cap:
                        out.append((route, T, col_cost))
                        if len(out) > max_columns:
                            raise _TooManyRoutes(f"more than {max_columns} routes")
                    level.append(label)
                    if len(level) > max_columns:  # labels kept in memory, checked as they grow
                        raise _TooManyRoutes(f"more than {max_columns} labels of {len(route)} tasks")
        return out

    @property
    def exact(self) -> bool:
        return all(pw.p == 1.0 for pw in self.powers)

    def tangent(self, pw: _Power, t0: float) -> tuple[dict[int, float], float]:
        return _Model.tangent(self, pw, t0)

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

    def power_points(self, ev: Evaluation) -> list[tuple[_Power, float]]:
        vals = self.values_of(ev)
        if vals is None:
            con = self.ci.instance.constraints
            g = max(0.0, float(ev.agv_finish.max() - con.zeta * ev.agv_finish.mean()))
            return [(pw, g) for pw in self.powers if pw.p != 1.0]
        return [(pw, float(vals[pw.t])) for pw in self.powers if pw.p != 1.0]


class _TooManyRoutes(Exception):
    """Route enumeration would exceed its column or time budget (the arc model is used instead)."""


def _undominated(labels: list, kappa: float, ranged: bool) -> list:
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


class MipSolver:
    """Arc-based MILP solved by HiGHS; exact for linear terms, tangent refinement for powers.

    Parameters
    ----------
    log_to_console
        Let HiGHS print its log (on stderr).
    timing
        ``"auto"`` (default: the route model, else the arc phases of :data:`AUTO_PHASES`),
        ``"arc"`` (the arc phases only) or one of :data:`TIMINGS` (that model only).
    capacity_rounds
        Separation rounds of capacity cuts at the arc model's root LP (0: none).
    max_route_columns
        Cap on the route model's enumeration (routes kept, and labels of one length): past it
        the enumeration stops, its memory is freed and the arc model goes on with the time left
        (``stats["phases"]`` records the skip).
    """

    name = "mip"

    def __init__(self, log_to_console: bool = False, timing: str = "auto",
                 capacity_rounds: int = CAPACITY_ROUNDS, max_route_columns: int = MAX_ROUTE_COLUMNS):
        if timing not in TIMINGS + ("auto", "arc"):
            raise ValueError(f"mip: timing={timing!r}, expected auto, arc or one of {TIMINGS}")
        if capacity_rounds < 0:
            raise ValueError(f"mip: capacity_rounds={capacity_rounds!r}, expected >= 0")
        self.log_to_console = log_to_console
        self.timing = timing
        self.capacity_rounds = int(capacity_rounds)
        if max_route_columns < 1:
            raise ValueError(f"mip: max_route_columns={max_route_columns!r}, expected >= 1")
        self.max_route_columns = int(max_route_columns)

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        arcs = ci.num_agvs * ci.num_tasks**2
        if arcs > MAX_ARCS:
            raise SolverRefusedError(
                f"--solver mip: {ci.num_tasks} tasks x {ci.num_agvs} AGVs needs {arcs:,} arc variables, "
                f"above the cap of {MAX_ARCS:,}; use cpsat or routing")
        t0 = time.perf_counter()
        rule_ev = evaluate(ci, dispatch_shortest_first(ci))
        # Incumbent: the rule plan improved by a short descent (it prunes the MILP search).
        search_s = min(MAX_DESCENT_S, DESCENT_SHARE * budget.remaining())
        improved = evaluate(ci, improve(ci, rule_ev.routes, time.monotonic() + search_s, np.random.default_rng(seed),
                                        max_iters=DESCENT_BATCHES))
        source = "rule" if improved.routes == rule_ev.routes else "rule+ls"
        improved = _canonical(ci, improved)
        run = _Run(best=improved if improved.is_valid else None, source=source)
        phases = [(self.timing, 1.0)] if self.timing in ARC_TIMINGS else list(AUTO_PHASES)
        if self.timing in ("auto", "routes"):
            # The route model first (exact, strong LP) when an incumbent caps it to few routes.
            # Without an incumbent nothing prunes the routes and a hard-constraint proof of
            # infeasibility is the arc model's strength: "auto" then goes to the arc phases.
            left = budget.remaining() - TIME_MARGIN_S
            if left > 0 and (run.best is not None or self.timing == "routes"):
                now = time.monotonic()
                try:
                    self._phase(ci, run, "routes", now + left, budget, seed,
                                enumeration_deadline=now + ROUTE_ENUMERATION_SHARE * left)
                except _TooManyRoutes as exc:
                    log.info("mip: route model skipped (%s); arc model instead", exc)
                    run.phases.append({"timing": "routes", "skipped": str(exc),
                                       "seconds": round(time.monotonic() - now, 3)})
        for k, (timing, share) in enumerate(phases):
            left = budget.remaining() - TIME_MARGIN_S
            if left <= 0 or run.proven or run.infeasible:
                break
            last = k == len(phases) - 1
            phase_deadline = time.monotonic() + (left if last else share * left)
            self._phase(ci, run, timing, phase_deadline, budget, seed)

        stats = {
            "model": "route set-partitioning MILP (HiGHS)" if any(
                ph["timing"] == "routes" and "skipped" not in ph for ph in run.phases) else "arc MILP (HiGHS)",
            "timing": self.timing,
            "approximation": "none: exact MILP" if run.exact else
                             "tangent outer approximation of convex powers, refined adaptively",
            "milp_bound": run.lower if math.isfinite(run.lower) else None,
            "plan_from": run.source,
            "phases": run.phases,
            "stop_reason": "optimal" if run.proven else "infeasible" if run.infeasible else
                           "time_limit" if budget.remaining() <= TIME_MARGIN_S + 1e-3 or any(
                               "Time limit" in st for ph in run.phases for st in ph["highs_status"])
                           else "stalled",
        }
        runtime = time.perf_counter() - t0
        best = run.best
        if run.infeasible:
            if best is not None:  # a valid plan contradicts HiGHS: numerical trouble, claim nothing
                log.warning("mip: HiGHS reports infeasible but a valid plan exists")
                return build_solution(ci, self.name, best.routes, "feasible", runtime_s=runtime,
                                      seed=seed, stats=stats)
            return build_solution(ci, self.name, None, "infeasible", runtime_s=runtime, seed=seed, stats=stats)
        bound = None
        if math.isfinite(run.lower):
            bound = run.lower - _tol(run.lower)
            if best is not None:
                bound = min(bound, best.objective)
        if best is None:
            # No valid plan known: show the attempt with the fewest broken constraints.
            return build_solution(ci, self.name, improved.routes, "unknown", bound=bound, runtime_s=runtime,
                                  seed=seed, stats=stats)
        return build_solution(ci, self.name, best.routes, "optimal" if run.proven else "feasible", bound=bound,
                              runtime_s=runtime, seed=seed, stats=stats)

    def _phase(self, ci: CompiledInstance, run: "_Run", timing: str, deadline: float, budget: Budget,
               seed: int, enumeration_deadline: float | None = None) -> None:
        """Build the model for the current incumbent and solve it (with tangent rounds) until the deadline."""
        import highspy

        best = run.best
        f_cap = math.inf if best is None else best.objective + _tol(best.objective)
        if timing == "routes":
            model = _RouteModel(ci, f_cap, self.max_route_columns,
                                deadline if enumeration_deadline is None else enumeration_deadline)
        else:
            model = _Model(ci, f_cap, timing)
        run.exact = model.exact
        R = model.R
        with _stdout_to_stderr():
            h = highspy.Highs()
        h.setOptionValue("output_flag", bool(self.log_to_console))
        h.setOptionValue("log_to_console", bool(self.log_to_console))
        h.setOptionValue("mip_rel_gap", 0.0)
        h.setOptionValue("mip_abs_gap", 1e-9)
        h.setOptionValue("mip_feasibility_tolerance", MIP_FEASIBILITY_TOLERANCE)
        h.setOptionValue("random_seed", int(seed) % 2_147_483_647)
        h.setOptionValue("threads", max(1, int(budget.workers)))
        # HiGHS keeps one global thread scheduler per process, sized by the first run; a later run
        # asking for another thread count fails with status 'Not Set'. Reset it so each solve gets its own.
        highspy.Highs.resetGlobalScheduler(True)
        if timing == "routes":
            # Presolve (probing, dominated columns) takes tens of seconds on thousands of route
            # columns and a model of a few dozen rows gains little from it.
            h.setOptionValue("presolve", "off")

        lp = highspy.HighsLp()
        lp.num_col_ = len(R.lower)
        lp.num_row_ = len(R.row_lower)
        lp.col_cost_ = np.array(R.cost)
        lp.col_lower_ = np.array(R.lower)
        lp.col_upper_ = np.array(R.upper)
        lp.row_lower_ = np.array(R.row_lower)
        lp.row_upper_ = np.array(R.row_upper)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
        lp.a_matrix_.start_ = np.array(R.row_start, dtype=np.int32)
        lp.a_matrix_.index_ = np.array(R.row_index, dtype=np.int32)
        lp.a_matrix_.value_ = np.array(R.row_value)
        lp.integrality_ = [highspy.HighsVarType.kInteger if b else highspy.HighsVarType.kContinuous
                           for b in R.integer]
        h.passModel(lp)
        num_cuts = 0
        for pw, point in model.initial_cuts:
            _add_row(h, *model.tangent(pw, point))
            num_cuts += 1
        if best is not None:
            num_cuts += _add_tangents(h, model, best)

        if self.capacity_rounds and timing != "routes":
            num_cuts += _root_capacity_cuts(h, model, self.capacity_rounds)

        statuses: list[str] = []
        while True:
            left = min(deadline - time.monotonic(), budget.remaining() - TIME_MARGIN_S)
            if left <= 0:
                break
            h.setOptionValue("time_limit", float(left))  # per run (getRunTime is cumulative)
            start = model.values_of(run.best) if run.best is not None else None
            if start is not None:
                h.setSolution(_solution(highspy, start))
            h.run()
            status = h.getModelStatus()
            statuses.append(h.modelStatusToString(status))
            if status == highspy.HighsModelStatus.kInfeasible:
                run.infeasible = True
                break
            info = h.getInfo()
            if info.mip_dual_bound is not None and math.isfinite(info.mip_dual_bound):
                run.lower = max(run.lower, float(info.mip_dual_bound))
            found = None
            if info.primal_solution_status == 2:  # kSolutionStatusFeasible
                found = evaluate(ci, model.routes_from(h.getSolution().col_value))
                if found.is_valid and (run.best is None or found.objective < run.best.objective):
                    run.best, run.source = found, f"mip ({timing})"
            if status != highspy.HighsModelStatus.kOptimal:
                break
            if run.best is not None and run.best.objective <= run.lower + _tol(run.best.objective):
                run.proven = True
                break
            if model.exact:
                # HiGHS proved gap 0 but the evaluator disagrees: report honestly, claim nothing.
                log.warning("mip: HiGHS optimum %.9g but the evaluator scores its plan %.9g",
                            run.lower, found.objective if found else math.nan)
                break
            # Refine the tangents where the plan found (and the best one) actually lie.
            new = sum(_add_tangents(h, model, ev) for ev in {id(e): e for e in (found, run.best) if e}.values())
            num_cuts += new
            if new == 0:
                log.warning("mip: tangent refinement stalled at bound %.9g", run.lower)
                break
        run.phases.append({
            "timing": timing, "highs": h.version(), "objective_cap": f_cap if math.isfinite(f_cap) else None,
            "horizon": model.H,
            "columns": len(R.lower), "rows": h.getNumRow(), "binaries": int(sum(R.integer)),
            "interchangeable_agv_pairs": model.twins, "arcs_fixed_to_zero": model.fixed,
            "routes": len(model.columns) if timing == "routes" else None,
            "tangent_cuts": num_cuts, "highs_status": statuses, "seconds": round(h.getRunTime(), 3),
        })


@dataclass
class _Run:
    """What the phases of one solve share: the incumbent, the best bound and the verdicts."""

    best: Evaluation | None
    source: str
    lower: float = -math.inf
    proven: bool = False
    infeasible: bool = False
    exact: bool = True
    phases: list[dict] = field(default_factory=list)


def _interchangeable(inst, a: int, b: int) -> bool:
    """AGVs ``a`` and ``b`` are alike for every figure (same start, speed, availability, range)."""
    x, y = inst.agvs[a], inst.agvs[b]
    return (x.start, x.speed, x.available_at, x.max_distance) == (y.start, y.speed, y.available_at, y.max_distance)


def _canonical(ci: CompiledInstance, ev: Evaluation) -> Evaluation:
    """The same plan with the routes of interchangeable AGVs in the order the symmetry rows demand.

    Within each class of interchangeable AGVs (in instance order), busy AGVs come first, by
    increasing first task, idle ones last; without this a warm start breaking a symmetry row is
    rejected by HiGHS.
    """
    inst = ci.instance
    routes = list(ev.routes)
    placed: set[int] = set()
    for a in range(len(routes)):
        if a in placed:
            continue
        group = [b for b in range(a, len(routes)) if b == a or _interchangeable(inst, a, b)]
        placed.update(group)
        for b, r in zip(group, sorted((routes[b] for b in group), key=lambda r: (not r, r[0] if r else 0))):
            routes[b] = r
    routes_t = tuple(tuple(r) for r in routes)
    return ev if routes_t == tuple(tuple(r) for r in ev.routes) else evaluate(ci, routes_t)


def _root_capacity_cuts(h, model: _Model, rounds: int) -> int:
    """Add capacity rows violated by the LP relaxation, re-solving it up to ``rounds`` times."""
    import highspy

    h.setOptionValue("solve_relaxation", True)
    seen: set = set()
    added = 0
    try:
        for _ in range(rounds):
            h.run()
            if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
                break
            cuts = model.violated_capacity_cuts(h.getSolution().col_value, seen)
            for terms, rhs in cuts:
                _add_row(h, terms, rhs)
            added += len(cuts)
            if not cuts:
                break
    finally:
        h.setOptionValue("solve_relaxation", False)
    return added


def _add_row(h, terms: dict[int, float], lower: float) -> None:
    h.addRow(lower, math.inf, len(terms), np.array(list(terms), dtype=np.int32), np.array(list(terms.values())))


def _add_tangents(h, model: _Model, ev: Evaluation) -> int:
    """Tangents of every convex power at the plan's values (where none is yet); returns how many."""
    new = 0
    for pw, point in model.power_points(ev):
        if any(abs(point - q) <= 1e-9 * max(1.0, abs(q)) for q in pw.points):
            continue
        pw.points.append(point)
        _add_row(h, *model.tangent(pw, point))
        new += 1
    return new


def _tol(x: float) -> float:
    return OPTIMALITY_TOLERANCE * max(1.0, abs(x))


def _solution(highspy, values: np.ndarray):
    sol = highspy.HighsSolution()
    sol.col_value = values.tolist()
    sol.value_valid = True
    return sol


# -- agreement check against proven optima (python -m solvers.mip --check FOLDER) ------------------

CHECK_COLUMNS = ["instance", "num_tasks", "num_agvs", "status", "objective", "bound", "optimum", "agree",
                 "consistent", "proof_time_s", "runtime_s", "wall_s", "load_1min", "plan_from", "stop_reason"]
"""Columns of the check CSV: ``agree`` = proven optimal and equal to the optimum within
:data:`AGREE_RTOL` (relative); ``consistent`` = bound <= optimum <= objective (within the same
tolerance); ``proof_time_s`` = the solver's runtime when proven, else empty."""

AGREE_RTOL = 1e-5


def check(folder, optima_csv, time_limit_s: float, out, workers: int = 1, seed: int = 0,
          command: str = "", only: list[str] | None = None, solver: "MipSolver | None" = None) -> list[dict]:
    """Solve every instance of ``folder`` (one at a time) and compare with ``optima_csv``.

    One CSV row per instance is written (and flushed) to ``out`` as soon as it is solved; the file
    starts with ``#`` lines naming the command, the date, the machine, HiGHS and the load average.

    Parameters
    ----------
    folder, optima_csv, out
        Paths: the instances (``*.json``), the proven optima (columns ``instance`` and
        ``optimal_objective``) and the CSV to write.
    time_limit_s
        Budget of each solve.
    workers, seed
        HiGHS threads and seed.
    command
        The command line recorded in the header.
    only
        Instance names to solve (default: all).
    solver
        The configured solver (default: ``MipSolver()``).
    """
    import csv
    import datetime
    import platform
    from pathlib import Path

    import highspy

    from hybrid_sched.instance import load_instance

    with _stdout_to_stderr():
        highs_version = highspy.Highs().version()
    folder, out = Path(folder), Path(out)
    with open(optima_csv, newline="") as fh:
        optima = {r["instance"]: float(r["optimal_objective"])
                  for r in csv.DictReader(line for line in fh if not line.startswith("#"))}
    files = sorted(p for p in folder.glob("*.json") if not p.name.endswith(".expected.json"))
    if only:
        files = [p for p in files if p.stem in only]
    if not files:
        raise SystemExit(f"mip --check: {folder}: no *.json instances")
    solver = solver or MipSolver()
    rows = []
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        fh.write(f"# command: {command}\n")
        fh.write(f"# solver: mip timing={solver.timing} capacity_rounds={solver.capacity_rounds} "
                 f"time_limit_s={time_limit_s} workers={workers} seed={seed}\n")
        fh.write(f"# date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}\n")
        fh.write(f"# machine: {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}, "
                 f"HiGHS {highs_version}; load average at start (1/5/15 min): "
                 f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
        writer = csv.DictWriter(fh, fieldnames=CHECK_COLUMNS)
        writer.writeheader()
        for path in files:
            load_1 = os.getloadavg()[0]
            t0 = time.perf_counter()
            ci = load_instance(path)
            sol = solver.solve(ci, Budget(time_limit_s=time_limit_s, workers=workers), seed=seed)
            wall = time.perf_counter() - t0
            want = optima.get(path.stem)
            tol = AGREE_RTOL * max(1.0, abs(want)) if want is not None else 0.0
            agree = (want is not None and sol.status == "optimal" and sol.objective is not None
                     and abs(sol.objective - want) <= tol)
            consistent = (want is not None and sol.objective is not None and sol.objective >= want - tol
                          and (sol.bound is None or sol.bound <= want + tol))
            row = {
                "instance": path.stem, "num_tasks": ci.num_tasks, "num_agvs": ci.num_agvs, "status": sol.status,
                "objective": f"{sol.objective:.6f}" if sol.objective is not None else "",
                "bound": f"{sol.bound:.6f}" if sol.bound is not None else "",
                "optimum": "" if want is None else f"{want:.6f}", "agree": agree, "consistent": consistent,
                "proof_time_s": f"{sol.runtime_s:.2f}" if sol.status == "optimal" else "",
                "runtime_s": f"{sol.runtime_s:.2f}", "wall_s": f"{wall:.2f}", "load_1min": f"{load_1:.2f}",
                "plan_from": sol.stats.get("plan_from", ""), "stop_reason": sol.stats.get("stop_reason", ""),
            }
            writer.writerow(row)
            fh.flush()
            log.info("%s: %s %s (optimum %s) agree=%s in %.1f s", path.stem, sol.status, row["objective"],
                     row["optimum"], agree, wall)
            rows.append(row)
        proven = sum(r["status"] == "optimal" for r in rows)
        agreed = sum(r["agree"] for r in rows)
        times = [float(r["proof_time_s"]) for r in rows if r["proof_time_s"]]
        fh.write(f"# summary: {proven}/{len(rows)} proven optimal, {agreed}/{len(rows)} equal to the optimum; "
                 f"max proof time {max(times) if times else float('nan'):.2f} s; load average at end: "
                 f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m solvers.mip --check FOLDER --time-limit S --out CSV``: the agreement check."""
    import argparse
    import shlex
    from pathlib import Path

    p = argparse.ArgumentParser(prog="python -m solvers.mip", description="mip agreement check against optima")
    p.add_argument("--check", type=Path, required=True, metavar="FOLDER", help="folder of *.json instances")
    p.add_argument("--optima", type=Path, default=None,
                   help="CSV of proven optima (default: FOLDER/optima.csv)")
    p.add_argument("--time-limit", type=float, default=120.0, help="seconds per instance (default 120)")
    p.add_argument("--out", type=Path, required=True, help="CSV to write")
    p.add_argument("--workers", type=int, default=1, help="HiGHS threads (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="*", default=None, help="instance names (stems) to solve")
    p.add_argument("--timing", default="auto", choices=("auto", "arc") + TIMINGS,
                   help="model: auto (routes, else arcs), arc, or one model (default auto)")
    p.add_argument("--capacity-rounds", type=int, default=CAPACITY_ROUNDS,
                   help=f"capacity-cut rounds at the arc model's root (default {CAPACITY_ROUNDS})")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    command = "python -m solvers.mip " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    rows = check(args.check, args.optima or args.check / "optima.csv", args.time_limit, args.out,
                 workers=args.workers, seed=args.seed, command=command, only=args.only,
                 solver=MipSolver(timing=args.timing, capacity_rounds=args.capacity_rounds))
    return 0 if all(r["agree"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
