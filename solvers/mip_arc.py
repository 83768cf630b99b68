"""The arc MILP of the ``mip`` solver (HiGHS), built in the OR-Tools samples' sections.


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

Sections, one method each: :meth:`ArcModel._data`, :meth:`~ArcModel._variables` (the
objective's cost vector sits on the columns), :meth:`~ArcModel._constraints` (one comment per
family), :meth:`~ArcModel._objective` (tangent cuts of the convex powers); the solve and the
extraction are :class:`solvers.mip.MipSolver`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import Evaluation
from solvers.mip_rows import Power, Rows, add, balance_rows, initial_tangents, twin_pairs

ARC_TIMINGS = ("bigm", "flow", "both")
"""How arrival and finish times are tied to the arcs: two-sided big-M rows with bounds-derived
Ms, the time flow ``tau`` (a stronger LP, slower nodes), or both sets of rows."""


@dataclass(frozen=True)
class ArcData:
    """The data section's arrays (real units): speeds, times, lengths, earliest times and caps."""

    v: np.ndarray  # (m,) speeds
    avail: np.ndarray  # (m,) availability
    rel: np.ndarray  # (n,) releases
    loaded: np.ndarray  # (n,) loaded leg lengths
    start_len: np.ndarray  # (m, n) start of a -> pickup of j
    arc_len: np.ndarray  # (n, n) delivery of i -> pickup of j
    ret_len: np.ndarray  # (m, n) delivery of j -> start of a (0 without return legs)
    dur: np.ndarray  # (n,) pickup + delivery services
    H: float  # horizon of any completion (capped by the incumbent)
    Tcap: float  # horizon of any finish
    min_c: np.ndarray  # (n,) earliest completion
    lb_arr: np.ndarray  # (n,) earliest arrival at the pickup
    off_diag: np.ndarray  # (n, n) i != j
    price: np.ndarray  # (n,) alpha * weight
    due: np.ndarray  # (n,) due times (inf: none)
    priced_due: np.ndarray  # (n,) soft due time with a positive price
    c_cap: np.ndarray  # (n,) latest completion of a plan within the cap
    pen_cap: float  # largest penalty argument of a plan within the cap


class ArcModel:
    """The arc MILP of one instance (columns, rows, and the maps back to the plan)."""

    def __init__(self, ci: CompiledInstance, f_cap: float = math.inf, timing: str = "bigm"):
        if timing not in ARC_TIMINGS:
            raise ValueError(f"mip: timing={timing!r}, expected one of {ARC_TIMINGS}")
        self.ci = ci
        self.n, self.m = ci.num_tasks, ci.num_agvs
        self.R = Rows()
        self._data(f_cap)
        self._variables()
        self._constraints(timing)
        self._objective()

    # -- data -------------------------------------------------------------------------
    def _data(self, f_cap: float) -> None:
        """Travel times and lengths, the horizon, earliest completions, and the caps from ``f_cap``."""
        ci, obj, con, n, m = self.ci, self.ci.instance.objective, self.ci.instance.constraints, self.n, self.m
        D = np.asarray(ci.dist, dtype=float)
        v = np.asarray(ci.speed, dtype=float)
        avail = np.asarray(ci.available_at, dtype=float)
        rel = np.asarray(ci.release, dtype=float)
        ps, dsv = np.asarray(ci.pickup_service), np.asarray(ci.delivery_service)
        loaded = np.asarray(ci.loaded_dist, dtype=float)
        P, Q, S0 = ci.pickup, ci.delivery, ci.agv_start
        ret_on = con.return_to_start

        # -- data: travel times and lengths --------------------------------------
        start_len = D[S0][:, P]                    # [a, j] start -> pickup j
        arc_len = D[Q][:, P]                       # [i, j] delivery i -> pickup j
        ret_len = D[Q][:, S0].T if ret_on else np.zeros((m, n))  # [a, j] delivery j -> start a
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
        self.data = ArcData(v=v, avail=avail, rel=rel, loaded=loaded, start_len=start_len, arc_len=arc_len,
                            ret_len=ret_len, dur=dur, H=H, Tcap=Tcap, min_c=min_c, lb_arr=lb_arr,
                            off_diag=off_diag, price=price, due=due, priced_due=priced_due, c_cap=c_cap,
                            pen_cap=pen_cap)

    # -- variables --------------------------------------------------------------------
    def _variables(self) -> None:
        """Arc, start, end and idle binaries; times; the priced penalty columns."""
        ci, obj, con = self.ci, self.ci.instance.objective, self.ci.instance.constraints
        n, m, R = self.n, self.m, self.R
        d = self.data
        v, avail, rel, loaded, start_len, arc_len = d.v, d.avail, d.rel, d.loaded, d.start_len, d.arc_len
        ret_len, dur, H, Tcap, min_c, lb_arr = d.ret_len, d.dur, d.H, d.Tcap, d.min_c, d.lb_arr
        price, due, priced_due, c_cap, pen_cap = d.price, d.due, d.priced_due, d.c_cap, d.pen_cap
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

        # -- objective: the cost vector. Distance sits on the arcs, mean completion on C, makespan
        # on T_max; each penalty (tardiness, balance, range) is a column priced price * t^p (a convex
        # power through its tangent cuts, see _objective)
        self.powers: list[Power] = []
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

    # -- constraints ------------------------------------------------------------------
    def _constraints(self, timing: str) -> None:
        """Routing, timing (big-M rows and/or the time flow), cuts, symmetry, penalty rows."""
        ci, inst, con, n, m, R = self.ci, self.ci.instance, self.ci.instance.constraints, self.n, self.m, self.R
        d = self.data
        v, avail, rel, loaded, start_len, arc_len = d.v, d.avail, d.rel, d.loaded, d.start_len, d.arc_len
        ret_len, dur, H, Tcap, min_c, lb_arr = d.ret_len, d.dur, d.H, d.Tcap, d.min_c, d.lb_arr
        off_diag = d.off_diag
        # -- constraints: -----------------------------------------------------------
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
                    add(t, self.y[a, j], -float(avail[a] + start_len[a, j] / v[a]))
                    for i in range(n):
                        if i != j:
                            add(t, self.x[a, i, j], -float(min_c[i] + arc_len[i, j] / v[a]))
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
                    add(t, self.y[a, j], -float(avail[a] + start_len[a, j] / v[a]))
                    for i in range(n):
                        if i != j:
                            add(t, self.tau[a, i, j], -1.0)
                            add(t, self.x[a, i, j], -float(arc_len[i, j] / v[a]))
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
                add(t, self.y[a, j], -lt)
                for i in range(n):
                    if i != j:
                        add(t, self.x[a, i, j], -lt)
            R.row(t, float(dur[j]), float(dur[j]))
        # Finish time: T_a = C_last + return travel, or available_at when idle.
        for a in range(m):
            if timing in ("bigm", "both"):
                for j in range(n):
                    self._eq_if(self.T[a], {self.c[j]: -1.0}, float(ret_len[a, j] / v[a]), {self.e[a, j]: 1.0})
                R.row({self.T[a]: 1.0, self.o[a]: Tcap - float(avail[a])}, -math.inf, Tcap)
                t = {self.T[a]: 1.0}
                for j in range(n):
                    add(t, self.e[a, j], -float(min_c[j] + ret_len[a, j] / v[a]))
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
                add(t, self.y[a, j], -(start_len[a, j] / v[a] + work))
                add(t, self.e[a, j], -float(ret_len[a, j] / v[a]))
                for i in range(n):
                    if i != j:
                        add(t, self.x[a, i, j], -(arc_len[i, j] / v[a] + work))
            R.row(t, float(avail[a]), math.inf)
            t = {self.T[a]: 1.0}
            for j in range(n):
                add(t, self.e[a, j], -float(min_c[j] + ret_len[a, j] / v[a]))
            R.row(t, 0.0, math.inf)
        # No 2-cycles (implied by the times, but not in the LP relaxation).
        for i in range(n):
            for j in range(i + 1, n):
                R.row({self.x[a, p, q]: 1.0 for a in range(m) for p, q in ((i, j), (j, i))}, -math.inf, 1.0)
        # Symmetry: along each class of interchangeable AGVs (each to the next alike one in instance
        # order), idle ones come last and first tasks ascend.
        self.twins = 0
        for a, b in twin_pairs(inst, m):
            self.twins += 1
            R.row({self.o[a]: 1.0, self.o[b]: -1.0}, -math.inf, 0.0)
            t = {self.o[b]: -(n + 1.0)}
            for j in range(n):
                t[self.y[a, j]] = j + 1.0
                t[self.y[b, j]] = -(j + 1.0)
            R.row(t, -math.inf, -1.0)
        # Balance: T_max - zeta * T_avg, as a hard row or priced through g >= it.
        balance_rows(R, con.balance, con.zeta, self.Tmax, [self.T[a] for a in range(m)], self.g)
        # Tardiness: tard_j >= C_j - due_j (hard deadlines are the columns' upper bounds).
        for j, col in self.tard.items():
            R.row({col: 1.0, self.c[j]: -1.0}, -float(ci.due[j]), math.inf)
        # Range: over_a >= distance_a - max_distance_a.
        for a, col in self.over.items():
            t = {col: 1.0}
            for j in range(n):
                add(t, self.y[a, j], -float(start_len[a, j] + loaded[j]))
                add(t, self.e[a, j], -float(ret_len[a, j]))
                for i in range(n):
                    if i != j:
                        add(t, self.x[a, i, j], -float(arc_len[i, j] + loaded[j]))
            R.row(t, -float(ci.max_distance[a]), math.inf)

        # Capacity cuts (see capacity_cut): each task occupies an AGV at least p_j, from r_j on.
        into = np.where(off_diag, arc_len, math.inf).min(axis=0) / v.max() if n > 1 else np.full(n, math.inf)
        into = np.minimum(into, (start_len / v[:, None]).min(axis=0))
        self.occupy = dur + loaded / v.max() + into
        self.occupy_from = np.maximum(float(avail.min()), rel - into)

    # -- objective --------------------------------------------------------------------
    def _objective(self) -> None:
        """The convex powers of the cost: initial tangent cuts (exact already when p == 1)."""

        # Initial tangents on every convex power (exact already when p == 1).
        self.initial_cuts = initial_tangents(self.powers, self.R.upper)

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
            self.powers.append(Power(t, q, p))
        return t

    def _eq_if(self, lhs: int, rest: dict[int, float], const: float, ind: dict[int, float]) -> None:
        """Rows making ``lhs + rest == const`` whenever the indicator sum ``ind`` is 1 (big-M)."""
        t = dict(rest)
        add(t, lhs, 1.0)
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
            add(lo, col, -m_lo * val)
            add(hi, col, m_hi * val)
        self.R.row(lo, const - m_lo, math.inf)
        self.R.row(hi, -math.inf, const + m_hi)

    def _link(self, tau: int, arc: int, task: int) -> None:
        """``lb(C_task) * arc <= tau <= ub(C_task) * arc``: tau is C_task on the arc used, else 0."""
        R = self.R
        R.row({tau: 1.0, arc: -R.upper[self.c[task]]}, -math.inf, 0.0)
        R.row({tau: 1.0, arc: -R.lower[self.c[task]]}, 0.0, math.inf)

    def tangent(self, pw: Power, t0: float) -> tuple[dict[int, float], float]:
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
                    arr = float(ev.completion[i]) + self.data.arc_len[i, j] / v[a]
                else:
                    arr = prev_c + self.data.start_len[a, j] / v[a]
                val[self.u[j]] = pos + 1.0
                val[self.arr[j]] = arr
                val[self.s[j]] = float(ev.pickup_start[j])
                val[self.c[j]] = float(ev.completion[j])
                if j in self.w:
                    val[self.w[j]] = 1.0 if self.data.rel[j] > arr else 0.0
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

    def power_points(self, ev: Evaluation) -> list[tuple[Power, float]]:
        """Where the evaluator puts each power's argument for a plan (the new tangent points)."""
        vals = self.values_of(ev)
        return [(pw, float(vals[pw.t])) for pw in self.powers if pw.p != 1.0]
