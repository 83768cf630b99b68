"""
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

Determinism
-----------
With ``budget.deterministic`` every CP-SAT solve uses one worker and a
deterministic-time limit (``max_deterministic_time``) equal to its wall-clock
share, and the route enumeration is deterministic; the same seed then gives
the same schedule whenever every phase ends by proof or by its deterministic
limit. It can differ when the wall clock stops a phase first (a heavily
loaded machine) or stops the enumeration.

Modules
-------
:mod:`solvers.cpsat_circuit` builds the circuit model in the OR-Tools sections (data,
variables, constraints, objective; its docstring states the model, the rounding and what
the statuses mean), :mod:`solvers.cpsat_scale` rounds the data to integer ticks,
:mod:`solvers.cpsat_routes` enumerates routes and solves the set-partitioning model; this
module runs the phases (solve) and decides the status (extract).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from dataclasses import dataclass

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget
from solvers.cpsat_circuit import BuildStopped, CircuitModel
from solvers.cpsat_routes import MAX_COLUMNS, MAX_LABELS, TooManyLabels, enumerate_columns, solve_master
from solvers.rule import dispatch_shortest_first

logger = logging.getLogger(__name__)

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
"""Estimated model-building seconds per arc literal, and seconds to import OR-Tools (2-core machine,
unloaded); both are scaled by :func:`_load_factor`."""

MAX_CIRCUIT_ARCS = 400_000
"""Largest circuit model built (``num_agvs * (num_tasks + 1)**2`` arc literals): building takes
about 2.8 kB of Python memory per arc (measured on instances/medium), CP-SAT as much again, so
this keeps a solve near 1-2 GB; above it the best plan (the rule's, or the hint) is returned
as ``feasible`` (``stats["cp_status"] = "NOT_RUN"``, ``stats["circuit_skipped"]``)."""


class CpSatSolver:
    """CP-SAT circuit and route models: optimal only with a proof (see the module docstring).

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

    def _circuit(self, ci: CompiledInstance, budget: Budget, seed: int, limit: float, best: _Incumbent,
                 stats: dict) -> _CircuitResult:
        """One solve of the circuit model (warm-started from the best plan); offers its plan to ``best``."""
        t0 = time.perf_counter()
        # not worth starting when loading OR-Tools and building the model would use up what is
        # left (measured: about 6e-5 s per arc literal on the 2-core test machine)
        arcs = ci.num_agvs * (ci.num_tasks + 1) ** 2
        if arcs > MAX_CIRCUIT_ARCS:
            stats["cp_status"] = "NOT_RUN"
            stats["circuit_skipped"] = f"{arcs:,} arc literals, above the cap of {MAX_CIRCUIT_ARCS:,}"
            return _CircuitResult(False, None, True)
        overhead = (BUILD_S_PER_ARC * arcs + _import_s()) * _load_factor()
        if min(limit, budget.remaining() - EXTRACT_MARGIN_S) <= MIN_SOLVE_S + overhead:
            stats["cp_status"] = "NOT_RUN"  # no time left to build and search: keep the best plan
            return _CircuitResult(False, None, True)
        incumbent = best.objective if best.valid else math.inf
        try:
            # the estimate can be wrong (a loaded machine): the build itself checks the deadline
            built = CircuitModel(ci, incumbent, self.no_overlap, self.symmetry, self.exact_timetable,
                           deadline=budget.deadline - EXTRACT_MARGIN_S - MIN_SOLVE_S)
        except BuildStopped:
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

    def _routes(self, ci: CompiledInstance, budget: Budget, seed: int, best: _Incumbent, stats: dict,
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
        if limit <= MIN_SOLVE_S + _import_s() * _load_factor():
            # loading OR-Tools alone would pass the deadline (1 s budget at load 10 on 2 cores:
            # the import took 4 s there): keep the best plan
            stats[f"{tag}_cp_status"] = "NOT_RUN"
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


def _import_s() -> float:
    """Estimated seconds to import OR-Tools' CP-SAT, 0 once it is imported."""
    return 0.0 if "ortools.sat.python.cp_model" in sys.modules else IMPORT_S


def _load_factor() -> float:
    """How much slower than an idle machine a CPU-bound step runs now: 1-minute load per core (>= 1)."""
    try:
        return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))
    except OSError:  # no load average on this platform
        return 1.0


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
