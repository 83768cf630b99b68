"""The circuit model of the ``cpsat`` solver: one ``add_circuit`` per AGV (OR-Tools CP-SAT).

Built in the OR-Tools samples' sections, one method each: :meth:`CircuitModel._data`
(integer ticks, :mod:`solvers.cpsat_scale`), :meth:`~CircuitModel._variables`,
:meth:`~CircuitModel._constraints` (one comment per family), :meth:`~CircuitModel._objective`;
the solve and the extraction (:meth:`~CircuitModel.routes`) are run by
:class:`solvers.cpsat.CpSatSolver`.

The circuit model (fixed sections, as in the OR-Tools samples)
--------------------------------------------------------------
Data
    Every duration is an integer number of *ticks*: ``1 tick = 1 / time_scale``
    time units, with ``time_scale = 10**p`` the smallest power of ten at which
    every duration is an integer (decimal data), else the largest one that
    keeps the horizon (an upper bound on every completion time of every plan)
    below :data:`MAX_TIME_TICKS` and every power term (squared tardiness or
    balance excess, bounded through the incumbent) below :data:`MAX_PRODUCT`.
    Per AGV ``a`` and task ``j``: the empty travel into
    ``j`` from every possible predecessor (the AGV's start or another task's
    delivery), the task's processing ``pickup_service + loaded travel +
    delivery_service``, the return leg. Lengths (distance weight, range
    limits) get their own ``distance_scale`` the same way.
Variables
    ``x[a, i, j]`` arc literals of one circuit per AGV over node 0 (the AGV's
    start) and nodes ``1..n`` (tasks); ``x[a, j, j]`` is the skip literal
    ("``j`` is not on ``a``"), ``y[a, j] = not x[a, j, j]``. ``S[j]`` pickup
    start, ``C[j]`` completion, ``A[j]`` arrival at the pickup, ``T[a]`` finish,
    ``Tmax``.
Constraints
    * every task on exactly one AGV; one ``add_circuit`` per AGV;
    * the earliest timetable of spec section 3, *exactly*: the chosen incoming
      arc fixes ``A[j] = C[i] + e[a, i, j]`` (or ``available_at + e``), then
      ``S[j] = max(A[j], release[j])`` (``add_max_equality``), ``C[j] = S[j] +
      proc[a, j]``; ``T[a]`` equals the last completion plus the return leg
      (``available_at`` for an idle AGV) and ``Tmax = max T[a]``. Times are
      therefore functions of the plan: no idling, which would otherwise lower
      the soft balance penalty or satisfy a hard balance;
    * hard deadlines ``C[j] <= due[j]``, hard balance ``m Tmax <= zeta sum T``,
      both *relaxed* by the worst-case rounding error, so that the scaled
      model is a relaxation and its INFEASIBLE is a proof for the real
      instance;
    * soft terms ``max(0, g)^a`` and ``alpha w T^k`` through
      ``add_max_equality`` and ``add_multiplication_equality`` (integer
      exponents: exact); a non-integer exponent is replaced by tangent lines
      of the convex power (a relaxation: the bound stays valid) and recorded in
      ``stats["approximation"]``; such a solve is never called optimal;
    * strengthening (redundant): identical AGVs (same start, speed,
      availability and range) are ordered by their smallest task index, idle
      ones last; ``T[a] >= C[j] + return`` for every task on ``a``; ``T[a] >=
      available_at + sum_j y[a, j] (proc + cheapest empty approach)``; ``m Tmax
      >= sum T``; domains of ``S`` and ``C`` start at the earliest possible
      time of each task; optional intervals with ``add_no_overlap`` per AGV.
Objective
    ``F`` of spec section 4 with integer coefficients ``round(Q * c)``;
    unserved tasks cannot occur (every task is served).
Solve
    Warm start (``add_hint``) from the best plan known: the shortest-distance-first
    rule, or the caller's ``hint_routes`` when it is better (LNS sub-solves); the
    time limit is ``budget.remaining()`` less a margin for extraction;
    ``random_seed = seed``, ``num_workers = budget.workers``. With
    ``budget.deterministic`` one worker runs under a deterministic-time limit
    (``max_deterministic_time``), so the same seed gives the same schedule
    whenever the search stops by proof or by that limit (not when the wall
    clock stops it first on a slow machine).
Extract
    The routes are read off the arcs; objective, figures and status checks
    come from the evaluator through :func:`build_solution`.

Rounding and what the statuses mean (circuit model)
---------------------------------------------------
Rounding each duration to the nearest tick moves a model time away from the
real one by at most ``delta_t`` (recorded in ``stats``): the sum, over the
tasks, of the largest rounding error of any way of reaching and processing
the task, plus the largest error of a release or availability and of a
return leg (``max(.,.)`` is 1-Lipschitz, so the errors add along a route).
From ``delta_t``, the length error ``delta_d`` and the coefficient rounding,
:func:`_model_error` bounds ``E(U)``, how much the model objective of any plan
whose real objective is at most ``U`` can exceed that real objective. If
CP-SAT proves the scaled objective ``>= B`` then every plan better than the
best one found (real objective ``U``) has a real objective ``>= B - E(U)``,
so ``bound = min(U, B - E(U))`` is a proven lower bound of the real optimum.
CP-SAT runs with relative and absolute gap limits 0. The bound counts as
exact only when every exponent is an integer (a non-integer one is relaxed by
tangents, recorded in ``stats["approximation"]``, and then the solve is never
called optimal); ``optimal`` needs the certified gap ``(U - bound) / max(1,
U)`` to be at most :data:`CERTIFIED_GAP`, else a valid schedule is
``feasible`` with that bound. Integer data at the chosen resolution (grid maps, speed 1, integer
services) round without error, and then ``E`` is only coefficient rounding.
``infeasible`` is reported only when CP-SAT proves the relaxed model
infeasible (and no domain was narrowed by an incumbent's value). A model
solution that breaks a hard constraint under the evaluator (possible, as the
model is relaxed by the rounding error) is returned as ``unknown`` with its
violations, unless a valid schedule is at hand.
"""

from __future__ import annotations

import itertools
import math
import time
from fractions import Fraction

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import HARD_TOLERANCE
from solvers.cpsat_scale import frac as _frac
from solvers.cpsat_scale import integer_coefficients as _integer_coefficients
from solvers.cpsat_scale import is_int as _is_int
from solvers.cpsat_scale import power_increase as _power_increase
from solvers.cpsat_scale import scale as _scale

_TANGENTS = 24
"""Tangent lines per term when a non-integer exponent is relaxed."""


class BuildStopped(Exception):
    """The circuit model's build passed its deadline."""


class CircuitModel:
    """The CP-SAT circuit model of one instance (see the module docstring).

    Parameters
    ----------
    ci
        The compiled instance.
    incumbent
        Objective of the best known valid plan (``inf`` if none): caps the power terms' domains.
    no_overlap, symmetry
        Add the redundant interval view; order identical AGVs.
    exact
        Exact earliest-timetable equalities (None: exactly where idling could pay).
    deadline
        ``time.monotonic()`` after which the build stops with :class:`BuildStopped`.
    """

    def __init__(self, ci: CompiledInstance, incumbent: float, no_overlap: bool, symmetry: bool,
                 exact: bool | None, deadline: float | None = None):
        self.ci = ci
        self.deadline = math.inf if deadline is None else deadline
        self.incumbent = incumbent
        self.obj, self.con = ci.instance.objective, ci.instance.constraints
        self.n, self.m = ci.num_tasks, ci.num_agvs
        self.approximations: list[str] = []
        self.narrowed = False
        self._data()
        from ortools.sat.python import cp_model

        self.model = cp_model.CpModel()
        self._variables()
        self._constraints(no_overlap, symmetry, exact)
        self._objective()

    # -- data -------------------------------------------------------------------------
    def _data(self) -> None:
        """Which terms are on, the power terms' caps from the incumbent, the integer data."""
        ci, obj, con, m = self.ci, self.obj, self.con, self.m
        incumbent = self.incumbent
        self.has_due = has_due = np.isfinite(ci.due)
        self.tard_on = con.deadlines == "soft" and obj.alpha > 0 and bool(has_due.any())
        self.bal_on = con.balance == "soft" and con.mu > 0 and m > 1
        self.range_on = con.mu > 0 and bool(np.isfinite(ci.max_distance).any())
        # largest useful value of each power term's argument, from the incumbent's objective U:
        # a better plan has every term below U (the margins cover the rounding)
        self.caps_ok = caps_ok = math.isfinite(incumbent)
        power_caps: list[tuple[str, float | None, float, int]] = []
        if self.tard_on and obj.k >= 2:
            w_min = float(ci.weight[has_due].min())
            power_caps.append(("time", (incumbent / (obj.alpha * w_min)) ** (1 / obj.k) * 1.01 + 1.0
                               if caps_ok else None, obj.k, 1))
        if con.a >= 2 and self.bal_on:
            zd_m = Fraction(con.zeta).limit_denominator(10**4).denominator * m
            power_caps.append(("time", (incumbent / con.mu) ** (1 / con.a) * 1.01 + 1.0 if caps_ok else None,
                               con.a, zd_m))
        if con.a >= 2 and self.range_on:
            power_caps.append(("distance", (incumbent / con.mu) ** (1 / con.a) * 1.01 + 1.0 if caps_ok else None,
                               con.a, 1))
        self.sc = _scale(ci, power_caps)
        # zeta as a small exact fraction (its error enters the balance error bound)
        zf = Fraction(con.zeta).limit_denominator(10**4)
        self.zn, self.zd = zf.numerator, zf.denominator
        self.zeta_err = abs(con.zeta - self.zn / self.zd)

    # -- variables --------------------------------------------------------------------
    def _variables(self) -> None:
        """Arc literals of one circuit per AGV, assignment literals, times in ticks."""
        sc, md = self.sc, self.model
        n, m = self.n, self.m
        H = self.sc.horizon

        # -- variables: arcs of one circuit per AGV -----------------------------------
        x: dict[tuple[int, int, int], object] = {}  # x[a, i, j]: j right after i (-1: start, n: end)
        self._used: list = []
        self._arcs: list[list] = []
        y = [[None] * n for _ in range(m)]
        for a in range(m):
            self._check_deadline()
            arcs = []
            used = md.new_bool_var(f"used[{a}]")
            arcs.append((0, 0, ~used))
            for j in range(n):
                y[a][j] = md.new_bool_var(f"y[{a},{j}]")
                arcs.append((j + 1, j + 1, ~y[a][j]))
                for i in range(-1, n):
                    if i == j:
                        continue
                    lit = md.new_bool_var(f"x[{a},{i},{j}]")
                    x[a, i, j] = lit
                    arcs.append((i + 1, j + 1, lit))
                back = md.new_bool_var(f"x[{a},{j},end]")
                x[a, j, n] = back
                arcs.append((j + 1, 0, back))
            self._used.append(used)
            self._arcs.append(arcs)
        self.x, self.y = x, y

        # -- variables: times (ticks) -------------------------------------------------
        # earliest possible pickup start and completion of each task, over all AGVs
        first_start = np.array([min(max(sc.release[j], sc.avail[a] + int(sc.empty[a, :, j].min()))
                                    for a in range(m)) for j in range(n)])
        first_done = np.array([min(max(sc.release[j], sc.avail[a] + int(sc.empty[a, :, j].min())) + int(sc.proc[a, j])
                                   for a in range(m)) for j in range(n)])
        A = [md.new_int_var(0, H, f"A[{j}]") for j in range(n)]
        S = [md.new_int_var(int(first_start[j]), H, f"S[{j}]") for j in range(n)]
        C = [md.new_int_var(int(first_done[j]), H, f"C[{j}]") for j in range(n)]
        T = [md.new_int_var(int(sc.avail[a]), H, f"T[{a}]") for a in range(m)]
        tmax = md.new_int_var(int(sc.avail.max()), H, "Tmax")
        self.S, self.C, self.T, self.tmax, self.A = S, C, T, tmax, A

    # -- constraints ------------------------------------------------------------------
    def _constraints(self, no_overlap: bool, symmetry: bool, exact: bool | None) -> None:
        """Assignment, circuits, the exact timetable, redundant cuts, symmetry, hard constraints."""
        ci, sc, md = self.ci, self.sc, self.model
        con = self.con
        n, m = self.n, self.m
        x, y, used = self.x, self.y, self._used
        A, S, C, T, tmax = self.A, self.S, self.C, self.T, self.tmax
        ret_on = con.return_to_start
        inst = ci.instance
        has_due, ts, H = self.has_due, sc.time_scale, sc.horizon

        # -- constraints: every task on exactly one AGV; one circuit per AGV (a skipped node is
        # off the AGV; an AGV serving a task leaves its start node)
        for a in range(m):
            for j in range(n):
                md.add_implication(y[a][j], used[a])
            md.add_bool_or([y[a][j] for j in range(n)]).only_enforce_if(used[a])
            md.add_circuit(self._arcs[a])
        for j in range(n):
            md.add_exactly_one(y[a][j] for a in range(m))

        # -- constraints: timetable ----------------------------------------------------
        # exact earliest timetable where idling could pay (soft or hard balance); with a
        # regular objective (nondecreasing in every time) ">=" loses nothing: the earliest
        # timetable of the same plan is no worse, and that is what the evaluator times
        self.exact_timetable = (con.balance in ("soft", "hard") and m > 1) if exact is None else exact
        if not self.exact_timetable and con.balance in ("soft", "hard") and m > 1:
            self.approximations.append("timetable allows idling although the balance term could reward it")
        for j in range(n):
            self._check_deadline()
            if self.exact_timetable:
                md.add_max_equality(S[j], [A[j], int(sc.release[j])])
            else:
                md.add(S[j] >= A[j])
            for a in range(m):
                md.add(C[j] == S[j] + int(sc.proc[a, j])).only_enforce_if(y[a][j])
                md.add(A[j] == int(sc.avail[a]) + int(sc.empty[a, 0, j])).only_enforce_if(x[a, -1, j])
                for i in range(n):
                    if i != j:
                        md.add(A[j] == C[i] + int(sc.empty[a, i + 1, j])).only_enforce_if(x[a, i, j])
        for a in range(m):
            md.add(T[a] == int(sc.avail[a])).only_enforce_if(~self._used[a])
            for j in range(n):
                r = int(sc.ret[a, j]) if ret_on else 0
                md.add(T[a] == C[j] + r).only_enforce_if(x[a, j, n])
                # redundant: the finish is after every task of the AGV
                md.add(T[a] >= C[j] + r).only_enforce_if(y[a][j])
            # redundant: the finish is after all the work of the AGV
            md.add(T[a] >= int(sc.avail[a]) + sum(
                (int(sc.proc[a, j]) + int(sc.empty[a, :, j].min())) * y[a][j] for j in range(n)))
        md.add_max_equality(tmax, T)
        md.add(m * tmax >= sum(T))
        total_work = int(sum(min(int(sc.proc[a, j]) + int(sc.empty[a, :, j].min()) for a in range(m))
                             for j in range(n)))
        md.add(sum(T) >= int(sc.avail.sum()) + total_work)

        if no_overlap:
            # redundant: optional intervals of the tasks of each AGV do not overlap
            for a in range(m):
                ivs = [md.new_optional_interval_var(S[j], int(sc.proc[a, j]), C[j], y[a][j], f"iv[{a},{j}]")
                       for j in range(n)]
                md.add_no_overlap(ivs)

        # -- symmetry: identical AGVs ordered by smallest task index ------------------
        self.num_symmetry_groups = 0
        self.sym_groups: list[list[int]] = []
        if symmetry:
            groups: dict[tuple, list[int]] = {}
            for a, agv in enumerate(inst.agvs):
                groups.setdefault((agv.start, agv.speed, agv.available_at, agv.max_distance), []).append(a)
            for members in groups.values():
                if len(members) < 2:
                    continue
                self.num_symmetry_groups += 1
                self.sym_groups.append(members)
                u = {}
                for a in members:
                    prev = None
                    for j in range(n):
                        uj = md.new_bool_var(f"u[{a},{j}]")  # AGV a serves a task of index <= j
                        if prev is None:
                            md.add(uj == y[a][j])
                        else:
                            md.add_bool_or([prev, y[a][j]]).only_enforce_if(uj)
                            md.add_implication(prev, uj)
                            md.add_implication(y[a][j], uj)
                        u[a, j] = uj
                        prev = uj
                for a, b in itertools.pairwise(members):
                    md.add(u[b, 0] == 0)
                    for j in range(1, n):
                        md.add_implication(u[b, j], u[a, j - 1])

        # -- hard constraints, relaxed by the rounding error --------------------------
        if con.deadlines == "hard":
            for j in np.flatnonzero(has_due).tolist():
                due = float(ci.due[j])
                slack = sc.delta_t + HARD_TOLERANCE * max(1.0, due)
                md.add(C[j] <= math.floor((due + slack) * ts) + 1)
        if con.balance == "hard" and m > 1:
            # real: Tmax - zeta Tavg <= tol * max(1, Tmax); model error <= (1 + zeta) delta_t + zeta_err Tavg
            h_real = H / ts
            slack = (1 + con.zeta) * sc.delta_t + self.zeta_err * h_real + HARD_TOLERANCE * max(1.0, h_real)
            md.add(self.zd * m * tmax - self.zn * sum(T) <= math.ceil(slack * ts * self.zd * m) + 1)

    # -- objective --------------------------------------------------------------------
    def _objective(self) -> None:
        """``F`` of spec section 4 with integer coefficients (power terms exact or by tangents)."""
        ci, sc, md = self.ci, self.sc, self.model
        obj, con = self.obj, self.con
        n, m = self.n, self.m
        x, tmax, C, T = self.x, self.tmax, self.C, self.T
        ret_on = con.return_to_start
        has_due, caps_ok, incumbent = self.has_due, self.caps_ok, self.incumbent
        ts, ds, H = sc.time_scale, sc.distance_scale, sc.horizon
        # -- objective: terms ----------------------------------------------------------
        terms: list[tuple] = []  # (real coefficient, expr, max value, name, exact decimal coefficient or None)
        self.errors: list[tuple[str, float, float]] = []  # (term, delta of its argument, exponent)
        if obj.makespan > 0:
            terms.append((obj.makespan / ts, tmax, H, "makespan", _frac(obj.makespan) / ts))
        if obj.mean_completion > 0:
            terms.append((obj.mean_completion / (n * ts), sum(C), n * H, "mean_completion",
                          _frac(obj.mean_completion) / (n * ts)))
        dist_expr = None
        self.D: list = []
        d_max = int(sc.d_empty.max(axis=(0, 1)).sum() + sc.d_loaded.sum() + m * sc.d_ret.max()) + 1
        if obj.distance > 0 or self.range_on:
            self.D = []
            for a in range(m):
                e = sum(int(sc.d_empty[a, i + 1, j] + sc.d_loaded[j]) * x[a, i, j]
                        for i in range(-1, n) for j in range(n) if i != j)
                if ret_on:
                    e = e + sum(int(sc.d_ret[a, j]) * x[a, j, n] for j in range(n))
                # a variable, not the sum itself: an add_max_equality over a weighted sum of
                # literals makes CP-SAT's presolve (PropagateAndReduceLinMax) build the exact
                # domain of the sum, up to 2^(arcs) intervals (8.5 GB and no return on
                # tests/data/repro/hard-balance-8-tasks.json)
                d_var = md.new_int_var(0, d_max, f"D[{a}]")
                md.add(d_var == e)
                self.D.append(d_var)
            dist_expr = sum(self.D)
        if obj.distance > 0:
            terms.append((obj.distance / ds, dist_expr, d_max, "distance", _frac(obj.distance) / ds))

        # tardiness: alpha * w * T^k
        if self.tard_on:
            k = obj.k
            for j in np.flatnonzero(has_due).tolist():
                w = float(ci.weight[j])
                due_t = round(float(ci.due[j]) * ts)
                cap = H
                if caps_ok:
                    t_cap = (incumbent / (obj.alpha * w)) ** (1 / k) + sc.delta_t + 1.0 / ts
                    cap = min(H, math.ceil(t_cap * ts) + 2)
                    self.narrowed = self.narrowed or cap < H
                tard = md.new_int_var(0, cap, f"tard[{j}]")
                md.add_max_equality(tard, [C[j] - due_t, 0])
                due_err = abs(due_t / ts - float(ci.due[j]))
                self.errors.append(("tardiness", sc.delta_t + due_err, k, obj.alpha * w))
                pw, pmax = self._power(tard, cap, k, f"tard[{j}]")
                terms.append((obj.alpha * w / ts**k, pw, pmax, f"tardiness[{j}]",
                              _frac(obj.alpha) * _frac(w) / ts ** int(k) if _is_int(k) else None))
        # soft balance: mu * max(0, Tmax - zeta Tavg)^a, in units 1 / (ts zd m)
        if self.bal_on:
            unit = ts * self.zd * m
            g_max = self.zd * m * H
            cap = g_max
            if caps_ok:
                g_cap = (incumbent / con.mu) ** (1 / con.a) + (1 + con.zeta) * sc.delta_t + self.zeta_err * H / ts
                cap = min(g_max, math.ceil(g_cap * unit) + 2)
                self.narrowed = self.narrowed or cap < g_max
            g = md.new_int_var(0, cap, "balance_excess")
            # the signed excess as its own variable (see D[a] above: no sum inside a max)
            signed = md.new_int_var(-self.zn * m * H, self.zd * m * H, "balance_signed_excess")
            md.add(signed == self.zd * m * tmax - self.zn * sum(T))
            md.add_max_equality(g, [signed, 0])
            self.errors.append(("balance", (1 + con.zeta) * sc.delta_t + self.zeta_err * H / ts, con.a, con.mu))
            pw, pmax = self._power(g, cap, con.a, "balance")
            terms.append((con.mu / unit**con.a, pw, pmax, "balance",
                          _frac(con.mu) / unit ** int(con.a) if _is_int(con.a) else None))
        # range: mu * max(0, distance_a - max_distance_a)^a
        if self.range_on:
            for a in np.flatnonzero(np.isfinite(ci.max_distance)).tolist():
                lim = float(ci.max_distance[a])
                lim_t = round(lim * ds)
                cap = d_max
                if caps_ok:
                    o_cap = (incumbent / con.mu) ** (1 / con.a) + sc.delta_d + 1.0 / ds
                    cap = min(d_max, math.ceil(o_cap * ds) + 2)
                    self.narrowed = self.narrowed or cap < d_max
                over = md.new_int_var(0, cap, f"over[{a}]")
                md.add_max_equality(over, [self.D[a] - lim_t, 0])
                self.errors.append(("range", sc.delta_d + abs(lim_t / ds - lim), con.a, con.mu))
                pw, pmax = self._power(over, cap, con.a, f"over[{a}]")
                terms.append((con.mu / ds**con.a, pw, pmax, f"range[{a}]",
                              _frac(con.mu) / ds ** int(con.a) if _is_int(con.a) else None))
        self.linear_errors = [("makespan", obj.makespan * sc.delta_t),
                              ("mean_completion", obj.mean_completion * sc.delta_t),
                              ("distance", obj.distance * sc.delta_d)]

        # integer coefficients: exact (decimal data, common denominator Q) when they fit,
        # else round(Q * c) with Q fixed by the largest possible activity
        self.q, coefs, self.coef_rel_err = _integer_coefficients(terms)
        if terms:
            md.minimize(sum(ic * t[1] for ic, t in zip(coefs, terms)))
        self.terms = [(t[3], ic) for ic, t in zip(coefs, terms)]

    def _check_deadline(self) -> None:
        if time.monotonic() > self.deadline:
            raise BuildStopped

    def _power(self, v, cap: int, p: float, name: str):
        """``v^p`` as a model expression and its upper bound (exact for integer p; tangents otherwise)."""
        md = self.model
        if _is_int(p):
            k = int(p)
            if k == 1:
                return v, cap
            cur, cur_max = v, cap
            for i in range(2, k + 1):
                nxt = md.new_int_var(0, cur_max * cap, f"{name}^{i}")
                md.add_multiplication_equality(nxt, [cur, v])
                cur, cur_max = nxt, cur_max * cap
            return cur, cur_max
        self.approximations.append(f"{name}: x^{p:g} relaxed by {_TANGENTS} tangent lines")
        top = cap**p
        yv = md.new_int_var(0, math.ceil(top), f"{name}^{p:g}")
        for i in range(1, _TANGENTS + 1):
            x0 = cap * i / _TANGENTS
            f0, slope = x0**p, p * x0 ** (p - 1)
            # 1000 y >= floor(1000 (f0 - slope x0)) + floor(1000 slope) x: below the tangent for x >= 0
            md.add(1000 * yv >= math.floor(1000 * (f0 - slope * x0)) + math.floor(1000 * slope) * v)
        return yv, math.ceil(top)

    def model_error(self, u: float) -> float:
        """Upper bound of ``model objective - real objective`` over plans with real objective <= ``u``."""
        delta = sum(e for _, e in self.linear_errors)
        tard = [(d, p, coef) for name, d, p, coef in self.errors if name == "tardiness"]
        if tard and tard[0][1] > 1:
            # sum_j c_j ((T_j + d)^k - T_j^k) <= k d 2^(k-2) sum_j c_j (T_j^(k-1) + d^(k-1)) (convexity),
            # and by Hoelder sum_j c_j T_j^(k-1) <= W^(1/k) (sum_j c_j T_j^k)^((k-1)/k), sum_j c_j T_j^k <= u
            k = tard[0][1]
            d = max(t[0] for t in tard)
            w = sum(t[2] for t in tard)
            delta += k * d * 2 ** max(0.0, k - 2) * (w ** (1 / k) * u ** ((k - 1) / k) + w * d ** (k - 1))
        for name, d, p, coef in self.errors:
            if name == "tardiness" and p > 1:
                continue
            v_cap = (u / coef) ** (1 / p) if coef > 0 else 0.0
            delta += coef * _power_increase(v_cap, d, p)
        return self.coef_rel_err * (u + delta) + delta

    def hint(self, routes) -> None:
        """Warm start from a plan: arcs, assignment and the model's own times (a complete hint)."""
        md, n, sc = self.model, self.n, self.sc
        routes = [tuple(r) for r in routes]
        # identical AGVs: hand the routes out in the order the symmetry constraint wants
        for members in self.sym_groups:
            rs = sorted((routes[a] for a in members), key=lambda r: min(r) if r else n)
            for a, r in zip(members, rs):
                routes[a] = r
        on = set()
        for a, r in enumerate(routes):
            prev = -1
            for j in r:
                on.add((a, prev, j))
                prev = j
            if r:
                on.add((a, prev, n))
        for key, lit in self.x.items():
            md.add_hint(lit, key in on)
        ret_on = self.ci.instance.constraints.return_to_start
        finish = []
        for a in range(self.m):
            served = set(routes[a])
            for j in range(n):
                md.add_hint(self.y[a][j], j in served)
            md.add_hint(self._used[a], bool(routes[a]))
            t, prev = int(sc.avail[a]), -1
            for j in routes[a]:
                arrive = t + int(sc.empty[a, prev + 1, j])
                if self.exact_timetable:
                    start = max(arrive, int(sc.release[j]))
                else:
                    start = max(arrive, int(self.S[j].proto.domain[0]))
                md.add_hint(self.A[j], arrive)
                md.add_hint(self.S[j], start)
                t = start + int(sc.proc[a, j])
                md.add_hint(self.C[j], t)
                prev = j
            if routes[a] and ret_on:
                t += int(sc.ret[a, prev])
            md.add_hint(self.T[a], t)
            finish.append(t)
        md.add_hint(self.tmax, max(finish))

    def routes(self, solver) -> tuple[tuple[int, ...], ...]:
        """Task orders read off the arc literals of a solution."""
        n = self.n
        out = []
        for a in range(self.m):
            succ = {}
            for (aa, i, j), lit in self.x.items():
                if aa == a and j < n and solver.boolean_value(lit):
                    succ[i] = j
            route, cur = [], -1
            while cur in succ:
                cur = succ[cur]
                route.append(cur)
            out.append(tuple(route))
        return tuple(out)

    def stats(self) -> dict:
        sc = self.sc
        return {
            "time_scale": sc.time_scale,
            "time_resolution": 1.0 / sc.time_scale,
            "distance_scale": sc.distance_scale,
            "horizon_ticks": sc.horizon,
            "delta_t": sc.delta_t,
            "delta_d": sc.delta_d,
            "objective_scale_q": self.q,
            "coefficient_rel_error": self.coef_rel_err,
            "approximation": list(self.approximations) or None,
            "domains_narrowed_by_incumbent": self.narrowed,
            "symmetry_groups": self.num_symmetry_groups,
            "exact_timetable": self.exact_timetable,
        }
