"""Exact CP-SAT models of assignment and sequencing (OR-Tools).

Two models, run in three phases within ``budget.remaining()``:

1. the *circuit model* below (one ``add_circuit`` per AGV), warm-started from
   the shortest-distance-first rule; on instances of at most
   :data:`ROUTE_MAX_TASKS` tasks it runs only briefly (:data:`QUICK_SHARE` of
   the budget, at most :data:`QUICK_S` seconds), to find a good incumbent;
2. on those instances, the *route model* of :mod:`solvers.cpsat_routes`:
   a labelling enumeration of non-dominated routes per AGV (pruned by the
   incumbent) and a set-partitioning CP-SAT model over them, built as a
   relaxation, so that its proven bound is a lower bound of the real optimum
   with no rounding argument; when a soft balance penalty keeps the gap
   open, a second enumeration with balance-aware dominance makes the
   set-partitioning model exact;
3. the circuit model again with the time left, from the best plan, when no
   certificate was reached.

Every plan is timed by the evaluator; the reported ``bound`` is the best
proven lower bound of the real objective; ``optimal`` is claimed only when
the best valid plan is within :data:`CERTIFIED_GAP` (relative) of it, and the
bound does not rest on an approximation (below). ``stats`` records each
phase (``cp_status``, ``route_*``, ``route_exact_*``), the resolution, the
rounding-error bounds, ``bound_source`` and ``certified_gap``.

The circuit model (fixed sections, as in the OR-Tools samples)
--------------------------------------------------------------
Data
    Every duration is an integer number of *ticks*: ``1 tick = 1 / time_scale``
    time units, with ``time_scale = 10**p`` the smallest power of ten at which
    every duration is an integer (decimal data), else the largest one that
    keeps the horizon (an upper bound on every completion time of every plan)
    below :data:`MAX_TIME_TICKS` and every power term (squared tardiness or
    balance excess, bounded through the incumbent) below :data:`MAX_PRODUCT`. Per AGV ``a`` and task ``j``: the empty travel into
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

Determinism
-----------
With ``budget.deterministic`` every CP-SAT solve uses one worker and a
deterministic-time limit (``max_deterministic_time``) equal to its wall-clock
share, and the route enumeration is deterministic; the same seed then gives
the same schedule whenever every phase ends by proof or by its deterministic
limit. It can differ when the wall clock stops a phase first (a heavily
loaded machine) or stops the enumeration.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import HARD_TOLERANCE, evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget
from solvers.cpsat_routes import MAX_COLUMNS, MAX_LABELS, TooManyLabels, enumerate_columns, solve_master
from solvers.rule import dispatch_shortest_first

logger = logging.getLogger(__name__)

MAX_TIME_TICKS = 10**9
"""Largest horizon in ticks when every term is linear in the times."""

MAX_PRODUCT = 10**12
"""Largest value of a power term ``v^p`` in ticks (so that its integer coefficient keeps precision)."""

MAX_OBJECTIVE_ACTIVITY = 2**60
"""Upper bound on the integer objective's activity, which fixes the coefficient scale ``Q``."""

CERTIFIED_GAP = 1e-5
"""Largest relative gap ``(objective - bound) / max(1, objective)`` that is still reported optimal."""

ROUTE_MAX_TASKS = 14
"""Largest instance on which the route-enumeration model is tried."""

PRESOLVE_MAX_TASKS = 20
"""Above this many tasks the circuit model is solved without CP-SAT presolve."""

QUICK_SHARE, QUICK_S = 0.15, 1.5
"""Before the route model: the circuit model runs this share of the budget, at most this many seconds."""

EXTRACT_MARGIN_S = 0.05
"""Seconds kept from the budget for reading the solution and building the result."""

MIN_SOLVE_S = 0.05
"""A circuit-model solve is not even built with less search time than this left."""

BUILD_S_PER_ARC, IMPORT_S = 6e-5, 0.4
"""Estimated model-building seconds per arc literal, and seconds to import OR-Tools (2-core machine)."""

MAX_CIRCUIT_ARCS = 400_000
"""Largest circuit model built (``num_agvs * (num_tasks + 1)**2`` arc literals): building takes
about 2.8 kB of Python memory per arc (measured on instances/medium), CP-SAT as much again, so
this keeps a solve near 1-2 GB; above it the best plan (the rule's, or the hint) is returned
as ``feasible`` (``stats["cp_status"] = "NOT_RUN"``, ``stats["circuit_skipped"]``)."""

_TANGENTS = 24
"""Tangent lines per term when a non-integer exponent is relaxed."""


@dataclass
class _Scaled:
    """Integer data of the model and the rounding errors (real units)."""

    time_scale: int
    distance_scale: int
    empty: np.ndarray  # (m, n + 1, n) ticks: from start (row 0) or delivery of task i-1 to pickup of j
    proc: np.ndarray  # (m, n) ticks
    ret: np.ndarray  # (m, n) ticks: delivery of j back to the AGV's start
    release: np.ndarray  # (n,) ticks
    avail: np.ndarray  # (m,) ticks
    d_empty: np.ndarray  # (m, n + 1, n) distance ticks
    d_loaded: np.ndarray  # (n,) distance ticks
    d_ret: np.ndarray  # (m, n) distance ticks
    horizon: int  # ticks
    delta_t: float
    delta_d: float


def _pow10_scale(horizon: float, limit: int) -> int:
    """Largest ``10**p`` (p >= 0) with ``horizon * 10**p <= limit``."""
    if horizon <= 0:
        return 1
    p = math.floor(math.log10(limit / horizon))
    return 10 ** max(0, p)


def _exact_scale(values: list[np.ndarray], limit: int) -> int | None:
    """Smallest ``10**p <= limit`` at which every value is an integer (to float noise), or None."""
    flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])
    flat = flat[np.isfinite(flat)]
    scale = 1
    while scale <= limit:
        xs = flat * scale
        if np.all(np.abs(xs - np.rint(xs)) <= 1e-9 * np.maximum(1.0, np.abs(xs))):
            return scale
        scale *= 10
    return None


def _round(x: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer ticks and the absolute rounding error in real units."""
    xs = np.rint(np.asarray(x, dtype=float) * scale)
    return xs.astype(np.int64), np.abs(xs / scale - x)


def _scale(ci: CompiledInstance, power_caps: list[tuple[str, float | None, float, int]]) -> _Scaled:
    """Round every duration and length of ``ci`` to ticks.

    ``power_caps``: for every power term ``v^p`` (p >= 2), ``(kind, cap, p, mult)`` with kind
    ``time`` or ``distance``, ``cap`` the largest value of ``v`` in real units (None: the
    horizon) and ``v`` counted in units of ``1 / (scale * mult)``; the scale keeps every
    ``(cap * scale * mult)^p`` below :data:`MAX_PRODUCT`.
    """
    inst = ci.instance
    n, m = ci.num_tasks, ci.num_agvs
    speed = ci.speed
    origin = np.empty((m, n + 1), dtype=np.int64)  # key node of each predecessor, per AGV
    for a in range(m):
        origin[a, 0] = ci.agv_start[a]
        origin[a, 1:] = ci.delivery
    lengths = ci.dist[origin[:, :, None], ci.pickup[None, None, :]]  # (m, n+1, n)
    ret_len = ci.dist[ci.delivery[None, :], ci.agv_start[:, None]]  # (m, n)
    proc = ci.pickup_service[None, :] + ci.loaded_dist[None, :] / speed[:, None] + ci.delivery_service[None, :]
    empty = lengths / speed[:, None, None]
    ret = ret_len / speed[:, None]
    back = ret.max(axis=1) if inst.constraints.return_to_start else np.zeros(m)
    horizon = (max(ci.available_at.max(), ci.release.max())
               + float((empty.max(axis=(0, 1)) + proc.max(axis=0)).sum()) + float(back.max()))
    t_limit = _pow10_scale(horizon, MAX_TIME_TICKS)
    for kind, cap, p, mult in power_caps:
        if kind == "time":
            t_limit = min(t_limit, _pow10_scale((horizon if cap is None else cap) * mult, int(MAX_PRODUCT ** (1 / p))))
    ts = _exact_scale([empty, proc, ret, ci.release, ci.available_at, ci.due], t_limit) or t_limit
    e_t, e_err = _round(empty, ts)
    p_t, p_err = _round(proc, ts)
    r_t, r_err = _round(ret, ts)
    rel_t, rel_err = _round(ci.release, ts)
    av_t, av_err = _round(ci.available_at, ts)
    delta_t = max(float(rel_err.max()), float(av_err.max())) + float((e_err.max(axis=(0, 1)) + p_err.max(axis=0)).sum())
    if inst.constraints.return_to_start:
        delta_t += float(r_err.max())
    d_total = float(lengths.max(axis=(0, 1)).sum() + ci.loaded_dist.sum() + m * ret_len.max())
    d_limit = _pow10_scale(d_total, MAX_TIME_TICKS)
    for kind, cap, p, mult in power_caps:
        if kind == "distance":
            d_limit = min(d_limit, _pow10_scale((d_total if cap is None else cap) * mult, int(MAX_PRODUCT ** (1 / p))))
    ds = _exact_scale([lengths, ci.loaded_dist, ret_len, ci.max_distance], d_limit) or d_limit
    de_t, de_err = _round(lengths, ds)
    dl_t, dl_err = _round(ci.loaded_dist, ds)
    dr_t, dr_err = _round(ret_len, ds)
    delta_d = float(de_err.max(axis=(0, 1)).sum() + dl_err.sum())
    if inst.constraints.return_to_start:
        delta_d += m * float(dr_err.max())
    horizon_t = int(max(av_t.max(), rel_t.max()) + (e_t.max(axis=(0, 1)) + p_t.max(axis=0)).sum()
                    + (r_t.max() if inst.constraints.return_to_start else 0)) + 1
    return _Scaled(ts, ds, e_t, p_t, r_t, rel_t, av_t, de_t, dl_t, dr_t, horizon_t, delta_t, delta_d)


def _frac(x: float) -> Fraction:
    """The shortest decimal that reads back as ``x``, as a fraction (data are written in decimal)."""
    return Fraction(repr(float(x)))


def _integer_coefficients(terms: list[tuple]) -> tuple[float, list[int], float]:
    """Scale ``Q``, integer coefficients and their largest relative error for the objective terms."""
    if not terms:
        return 1.0, [], 0.0
    fracs = [t[4] for t in terms]
    if all(f is not None for f in fracs):
        q = 1
        for f in fracs:
            q = q * f.denominator // math.gcd(q, f.denominator)
        ints = [int(f * q) for f in fracs]
        if sum(i * t[2] for i, t in zip(ints, terms)) <= MAX_OBJECTIVE_ACTIVITY and all(i > 0 for i in ints):
            # exact but for the decimal-vs-binary difference of the float data (one ulp)
            return float(q), ints, 1e-15
    activity = sum(t[0] * t[2] for t in terms)
    q = MAX_OBJECTIVE_ACTIVITY / activity if activity > 0 else 1.0
    ints = [max(1, round(t[0] * q)) for t in terms]
    err = max(abs(i / (t[0] * q) - 1) for i, t in zip(ints, terms))
    return q, ints, err


def _is_int(x: float) -> bool:
    return float(x).is_integer()


def _power_increase(value_cap: float, delta: float, power: float) -> float:
    """``(v + delta)^p - v^p`` at the largest ``v``: the worst change of a convex power term."""
    return (value_cap + delta) ** power - value_cap**power


class CpSatSolver:
    """Exact CP-SAT model; see the module docstring for the model and its statuses.

    Parameters
    ----------
    no_overlap
        Add optional intervals with ``add_no_overlap`` per AGV (a redundant view).
    symmetry
        Order identical AGVs by their smallest task index.
    exact_timetable
        Force (True) or drop (False) the exact earliest-timetable equalities; None
        (default) keeps them exactly where idling could pay: soft or hard balance.
    routes
        Use the route-enumeration (set-partitioning) model on instances of at most
        :data:`ROUTE_MAX_TASKS` tasks.
    max_route_labels, max_route_columns
        Caps of the route enumeration (labels made, routes kept per AGV; see
        :mod:`solvers.cpsat_routes`): past either the enumeration stops, its memory is freed,
        and the circuit model goes on with the time left (``stats["route_enumeration"]``).
    log_search
        Let CP-SAT log its search to stderr.
    parameters
        Extra CP-SAT parameters by name (set last, so they override).
    """

    name = "cpsat"

    def __init__(self, no_overlap: bool = True, symmetry: bool = True, exact_timetable: bool | None = None,
                 routes: bool = True, log_search: bool = False, parameters: dict | None = None,
                 max_route_labels: int = MAX_LABELS, max_route_columns: int = MAX_COLUMNS):
        if max_route_labels < 1 or max_route_columns < 1:
            raise ValueError(f"cpsat: max_route_labels={max_route_labels!r}, max_route_columns="
                             f"{max_route_columns!r}, expected >= 1")
        self.routes = routes
        self.max_route_labels = int(max_route_labels)
        self.max_route_columns = int(max_route_columns)
        self.parameters = dict(parameters or {})
        self.exact_timetable = exact_timetable
        self.no_overlap = no_overlap
        self.symmetry = symmetry
        self.log_search = log_search

    # ------------------------------------------------------------------ solve
    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0, *, hint_routes=None) -> Solution:
        """Solve ``ci`` within ``budget``; see the module docstring.

        Parameters
        ----------
        hint_routes
            Optional warm start: a plan (``routes[a]`` = task indices of AGV ``a``, in order). It
            is timed by the evaluator and offered as the first incumbent beside the rule (the
            better one wins; an invalid hint is used only while no valid plan is known), so every
            model is hinted with it (``add_hint`` on the circuit model's arcs, assignment and
            times) and its objective caps the power terms' domains and prunes the route
            enumeration. The result is never worse than a valid hint.
        """
        t0 = time.perf_counter()
        rule_routes = dispatch_shortest_first(ci)
        rule_ev = evaluate(ci, rule_routes)
        best = _Incumbent()
        best.offer(rule_ev, rule_routes, "rule")
        stats: dict = {"rule_objective": rule_ev.objective if rule_ev.is_valid else None}
        if hint_routes is not None:
            hint_routes = tuple(tuple(int(j) for j in r) for r in hint_routes)
            if len(hint_routes) != ci.num_agvs:
                raise ValueError(f"hint_routes: expected {ci.num_agvs} routes, got {len(hint_routes)}")
            hint_ev = evaluate(ci, hint_routes)
            best.offer(hint_ev, hint_routes, "hint")
            stats["hint_objective"] = hint_ev.objective if hint_ev.is_valid else None
        lower = -math.inf  # proven lower bound of the real optimum
        lower_exact = True  # False when the bound rests on an approximated model
        infeasible = False
        use_routes = self.routes and ci.num_tasks <= ROUTE_MAX_TASKS

        # phase 1: the circuit model; short when the route model follows (it finds good plans fast,
        # and their value prunes the route enumeration)
        left = budget.remaining() - EXTRACT_MARGIN_S
        limit = min(left * QUICK_SHARE, QUICK_S) if use_routes else left
        circ = self._circuit(ci, budget, seed, limit, best, stats)
        if circ.infeasible:
            infeasible = True
        elif circ.bound is not None:
            lower, lower_exact = circ.bound, circ.exact
        done = infeasible or best.certified(lower)

        # phase 2: route enumeration and the set-partitioning model (a relaxation when the soft
        # balance is priced by finish upper bounds); then, if a soft balance keeps the gap open,
        # the balance-exact enumeration (weaker dominance, exact finishes)
        con = ci.instance.constraints
        exact_ok = con.balance == "soft" and con.mu > 0 and ci.num_agvs > 1
        for balance_exact in (False, True):
            if done or not use_routes or budget.remaining() <= 2 * EXTRACT_MARGIN_S:
                break
            if balance_exact and not (exact_ok and best.valid):
                break
            res = self._routes(ci, budget, seed, best, stats, balance_exact)
            if res is not None:
                if res.bound == math.inf and not best.valid:
                    infeasible = True
                elif res.bound is not None and math.isfinite(res.bound) and res.bound > lower:
                    lower, lower_exact = res.bound, True
                    stats["bound_source"] = "route_exact" if balance_exact else "route"
            done = infeasible or best.certified(lower)

        # phase 3: the circuit model again with what is left, from the best plan
        if not done and use_routes and budget.remaining() > 0.25:
            circ = self._circuit(ci, budget, seed, budget.remaining() - EXTRACT_MARGIN_S, best, stats)
            if circ.infeasible:
                infeasible = True
            elif circ.bound is not None and circ.bound > lower:
                lower, lower_exact = circ.bound, circ.exact
                stats["bound_source"] = "circuit"

        stats["schedule_from"] = best.source
        # "proof": every phase ended by a proof, so the result does not depend on the clock;
        # "time_limit": a phase ended on its (wall-clock or deterministic) limit or was skipped
        stats["stop_reason"] = "proof" if infeasible or best.certified(lower) else "time_limit"
        if infeasible:
            status, chosen, bound = "infeasible", None, None
        elif best.valid:
            chosen = best.routes
            u = best.objective
            bound = min(u, lower) if math.isfinite(lower) else None
            if bound is not None:
                stats["certified_gap"] = (u - bound) / max(1.0, abs(u))
            status = "optimal" if best.certified(lower) and lower_exact else "feasible"
        else:
            chosen, bound = best.routes, None  # shown with its violations, never claimed
            status = "unknown"
        return build_solution(ci, self.name, chosen, status, bound=bound,
                              runtime_s=time.perf_counter() - t0, seed=seed, stats=stats)

    def _parameters(self, budget: Budget, seed: int, limit: float) -> dict:
        """CP-SAT parameters for one solve of at most ``limit`` seconds."""
        prm = {"max_time_in_seconds": max(0.001, limit), "random_seed": int(seed) % (2**31),
               "relative_gap_limit": 0.0, "absolute_gap_limit": 0.0, "log_search_progress": self.log_search}
        if budget.deterministic:
            prm["num_workers"] = 1
            prm["max_deterministic_time"] = max(0.001, limit)
        else:
            prm["num_workers"] = int(budget.workers)
        prm.update(self.parameters)
        return prm

    def _circuit(self, ci: CompiledInstance, budget: Budget, seed: int, limit: float, best: "_Incumbent",
                 stats: dict) -> "_CircuitResult":
        """One solve of the circuit model (warm-started from the best plan); offers its plan to ``best``."""
        t0 = time.perf_counter()
        # not worth starting when loading OR-Tools and building the model would use up what is
        # left (measured: about 6e-5 s per arc literal on the 2-core test machine)
        arcs = ci.num_agvs * (ci.num_tasks + 1) ** 2
        if arcs > MAX_CIRCUIT_ARCS:
            stats["cp_status"] = "NOT_RUN"
            stats["circuit_skipped"] = f"{arcs:,} arc literals, above the cap of {MAX_CIRCUIT_ARCS:,}"
            return _CircuitResult(False, None, True)
        overhead = BUILD_S_PER_ARC * arcs
        if "ortools.sat.python.cp_model" not in sys.modules:
            overhead += IMPORT_S
        if min(limit, budget.remaining() - EXTRACT_MARGIN_S) <= MIN_SOLVE_S + overhead:
            stats["cp_status"] = "NOT_RUN"  # no time left to build and search: keep the best plan
            return _CircuitResult(False, None, True)
        incumbent = best.objective if best.valid else math.inf
        try:
            # the estimate can be wrong (a loaded machine): the build itself checks the deadline
            built = _Model(ci, incumbent, self.no_overlap, self.symmetry, self.exact_timetable,
                           deadline=budget.deadline - EXTRACT_MARGIN_S - MIN_SOLVE_S)
        except _BuildStopped:
            stats["cp_status"] = "NOT_RUN"
            stats["circuit_skipped"] = f"the deadline came during the build ({time.perf_counter() - t0:.2f} s)"
            return _CircuitResult(False, None, True)
        built.hint(best.routes)
        stats.update(built.stats())
        stats["build_s"] = round(time.perf_counter() - t0, 4)
        limit = min(limit, budget.remaining() - EXTRACT_MARGIN_S)
        if limit <= 0:
            stats["cp_status"] = "NOT_RUN"
            return _CircuitResult(False, None, not built.approximations)
        from ortools.sat.python import cp_model  # lazy: a CLI run with no time left never loads OR-Tools

        solver = cp_model.CpSolver()
        prm = self._parameters(budget, seed, limit)
        if ci.num_tasks > PRESOLVE_MAX_TASKS and "cp_model_presolve" not in self.parameters:
            # presolve of a big circuit model (n^2 arcs per AGV) can eat a short budget whole
            # before the hinted plan is even improved
            prm["cp_model_presolve"] = False
        for key, value in prm.items():
            setattr(solver.parameters, key, value)
        code = solver.solve(built.model)
        stats.update(cp_status=solver.status_name(code), cp_wall_s=round(solver.wall_time, 4),
                     cp_deterministic_time=round(solver.deterministic_time, 4), num_workers=prm["num_workers"])
        if code == cp_model.INFEASIBLE:
            if not built.narrowed:
                return _CircuitResult(True, None, True)
            logger.warning("cpsat: circuit model with incumbent-narrowed domains is infeasible; keeping the plan")
            return _CircuitResult(False, None, True)
        if code not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
            return _CircuitResult(False, None, not built.approximations)
        routes = built.routes(solver)
        ev = evaluate(ci, routes)
        stats.update(model_objective=solver.objective_value / built.q,
                     model_bound=solver.best_objective_bound / built.q, cpsat_plan_objective=ev.objective,
                     num_conflicts=solver.num_conflicts, num_branches=solver.num_branches)
        best.offer(ev, routes, "cpsat")
        bound = None
        if best.valid:
            u = best.objective
            err = built.model_error(u)
            stats["model_error_bound"] = err
            bound = min(u, solver.best_objective_bound / built.q - err)
        return _CircuitResult(False, bound, not built.approximations)

    def _routes(self, ci: CompiledInstance, budget: Budget, seed: int, best: "_Incumbent", stats: dict,
                balance_exact: bool = False):
        """Route enumeration and the set-partitioning model; offers its plan to ``best``."""
        t0 = time.perf_counter()
        incumbent = best.objective if best.valid else math.inf
        reserve = max(0.2, 0.1 * budget.remaining())
        groups: dict[tuple, list[int]] = {}
        for a, agv in enumerate(ci.instance.agvs):
            groups.setdefault((agv.start, agv.speed, agv.available_at, agv.max_distance), []).append(a)
        columns: list = [None] * ci.num_agvs
        tag = "route_exact" if balance_exact else "route"
        try:
            for members in groups.values():
                cols = enumerate_columns(ci, members[0], incumbent, lambda: budget.remaining() < reserve,
                                         max_labels=self.max_route_labels, balance_exact=balance_exact,
                                         max_columns=self.max_route_columns)
                for a in members:
                    columns[a] = cols
        except TooManyLabels as exc:
            stats[f"{tag}_enumeration"] = f"stopped: {exc}"
            return None
        enum_s = time.perf_counter() - t0
        limit = budget.remaining() - EXTRACT_MARGIN_S
        if limit <= 0:
            return None
        res = solve_master(ci, columns, list(groups.values()),
                           self._parameters(budget, seed, limit), incumbent,
                           deadline=budget.deadline - EXTRACT_MARGIN_S)
        stats.update({f"{tag}_columns": res.num_columns, f"{tag}_enum_s": round(enum_s, 4),
                      f"{tag}_cp_status": res.cp_status, f"{tag}_cp_wall_s": round(res.wall_s, 4),
                      f"{tag}_model_objective": res.model_objective, f"{tag}_model_bound": res.bound})
        if res.routes is not None:
            ev = evaluate(ci, res.routes)
            stats[f"{tag}_plan_objective"] = ev.objective
            best.offer(ev, res.routes, "routes")
        return res


@dataclass
class _CircuitResult:
    infeasible: bool
    bound: float | None
    exact: bool


class _Incumbent:
    """The best plan seen: valid plans by objective; an invalid one only while no valid one exists."""

    def __init__(self) -> None:
        self.valid = False
        self.objective = math.inf
        self.routes = None
        self.source = None

    def offer(self, ev, routes, source: str) -> None:
        if ev.is_valid:
            if not self.valid or ev.objective < self.objective:
                self.valid, self.objective, self.routes, self.source = True, ev.objective, ev.routes, source
        elif not self.valid and (self.routes is None or source != "rule"):
            self.routes, self.source = ev.routes, source

    def certified(self, lower: float) -> bool:
        """The best plan is within :data:`CERTIFIED_GAP` of a proven lower bound."""
        return self.valid and (self.objective - lower) <= CERTIFIED_GAP * max(1.0, abs(self.objective))


class _BuildStopped(Exception):
    """The circuit model's build passed its deadline."""


class _Model:
    """The CP-SAT model of one instance (see the module docstring)."""

    def __init__(self, ci: CompiledInstance, incumbent: float, no_overlap: bool, symmetry: bool,
                 exact: bool | None, deadline: float | None = None):
        self.ci = ci
        self.deadline = math.inf if deadline is None else deadline
        inst = ci.instance
        obj, con = inst.objective, inst.constraints
        n, m = ci.num_tasks, ci.num_agvs
        self.n, self.m = n, m
        self.approximations: list[str] = []
        self.narrowed = False
        has_due = np.isfinite(ci.due)
        self.tard_on = con.deadlines == "soft" and obj.alpha > 0 and bool(has_due.any())
        self.bal_on = con.balance == "soft" and con.mu > 0 and m > 1
        self.range_on = con.mu > 0 and bool(np.isfinite(ci.max_distance).any())
        # largest useful value of each power term's argument, from the incumbent's objective U:
        # a better plan has every term below U (the margins cover the rounding)
        caps_ok = math.isfinite(incumbent)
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
        sc = _scale(ci, power_caps)
        self.sc = sc
        ts, ds = sc.time_scale, sc.distance_scale
        H = sc.horizon
        from ortools.sat.python import cp_model

        md = cp_model.CpModel()
        self.model = md

        # zeta as a small exact fraction (its error enters the balance error bound)
        zf = Fraction(con.zeta).limit_denominator(10**4)
        self.zn, self.zd = zf.numerator, zf.denominator
        self.zeta_err = abs(con.zeta - self.zn / self.zd)

        # -- variables: arcs of one circuit per AGV -----------------------------------
        x: dict[tuple[int, int, int], cp_model.IntVar] = {}
        y = [[None] * n for _ in range(m)]
        for a in range(m):
            self._check_deadline()
            arcs = []
            used = md.new_bool_var(f"used[{a}]")
            arcs.append((0, 0, ~used))
            for j in range(n):
                y[a][j] = md.new_bool_var(f"y[{a},{j}]")
                arcs.append((j + 1, j + 1, ~y[a][j]))
                md.add_implication(y[a][j], used)
                for i in range(-1, n):
                    if i == j:
                        continue
                    lit = md.new_bool_var(f"x[{a},{i},{j}]")
                    x[a, i, j] = lit
                    arcs.append((i + 1, j + 1, lit))
                back = md.new_bool_var(f"x[{a},{j},end]")
                x[a, j, n] = back
                arcs.append((j + 1, 0, back))
            md.add_bool_or([y[a][j] for j in range(n)]).only_enforce_if(used)
            md.add_circuit(arcs)
            self._used = getattr(self, "_used", []) + [used]
        self.x, self.y = x, y
        for j in range(n):
            md.add_exactly_one(y[a][j] for a in range(m))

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
        self.sym_groups: list[list[int]] = []
        ret_on = con.return_to_start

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
            for a in range(m):
                ivs = [md.new_optional_interval_var(S[j], int(sc.proc[a, j]), C[j], y[a][j], f"iv[{a},{j}]")
                       for j in range(n)]
                md.add_no_overlap(ivs)

        # -- symmetry: identical AGVs ordered by smallest task index ------------------
        self.num_symmetry_groups = 0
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
                for a, b in zip(members, members[1:]):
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

        # -- objective terms ----------------------------------------------------------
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
                due_t = int(round(float(ci.due[j]) * ts))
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
                lim_t = int(round(lim * ds))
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
        self.linear_errors = [("makespan", obj.makespan * sc.delta_t), ("mean_completion", obj.mean_completion * sc.delta_t),
                              ("distance", obj.distance * sc.delta_d)]

        # integer coefficients: exact (decimal data, common denominator Q) when they fit,
        # else round(Q * c) with Q fixed by the largest possible activity
        self.q, coefs, self.coef_rel_err = _integer_coefficients(terms)
        if terms:
            md.minimize(sum(ic * t[1] for ic, t in zip(coefs, terms)))
        self.terms = [(t[3], ic) for ic, t in zip(coefs, terms)]

    def _check_deadline(self) -> None:
        if time.monotonic() > self.deadline:
            raise _BuildStopped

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
                start = max(arrive, int(sc.release[j])) if self.exact_timetable else max(arrive, int(self.S[j].proto.domain[0]))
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

    def routes(self, solver: cp_model.CpSolver) -> tuple[tuple[int, ...], ...]:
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
