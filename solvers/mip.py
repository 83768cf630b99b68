"""The ``mip`` solver: a second exact model on HiGHS, written independently of the CP-SAT one.

Two MILPs, each described in its own module: the route set-partitioning model
(:mod:`solvers.mip_routes`, one binary per enumerated and evaluator-priced
route; tried first under ``timing="auto"``) and the three-index arc model with
the exact earliest timetable (:mod:`solvers.mip_arc`, the fallback when route
enumeration passes :data:`MAX_ROUTE_COLUMNS` routes or
:data:`ROUTE_ENUMERATION_SHARE` of the time). This module runs the phases,
keeps the best bound of any phase (each is valid) and decides the status.

Why the timetable must be exact, and how the arc model is strengthened (incumbent caps, propagated
earliest completions, busy-time and capacity cuts, symmetry breaking): :mod:`solvers.mip_arc`.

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

Modules: :mod:`solvers.mip_arc` (the arc model), :mod:`solvers.mip_routes` (the route model and
its bounded enumeration), :mod:`solvers.mip_rows` (the row builder and tangents they share); this
module runs the phases, decides the status and holds the ``--check`` harness.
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
from hybrid_sched.evaluator import Evaluation, evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget
from solvers.local_search import improve
from solvers.mip_arc import ARC_TIMINGS, ArcModel
from solvers.mip_routes import MAX_ROUTE_COLUMNS, RouteModel, TooManyRoutes
from solvers.mip_rows import interchangeable
from solvers.rule import dispatch_shortest_first

log = logging.getLogger(__name__)

MIP_FEASIBILITY_TOLERANCE = 1e-9
"""HiGHS ``mip_feasibility_tolerance`` (tight, because big-M rows amplify integrality slack)."""

OPTIMALITY_TOLERANCE = 1e-6
"""Relative (and absolute, below 1) gap between the evaluator's objective and the MILP bound
accepted as "met"; also what is subtracted from the MILP bound before it is reported."""

TIMINGS = ARC_TIMINGS + ("routes",)
"""The models: the arc model with one of :data:`ARC_TIMINGS`, or ``"routes"``, the
set-partitioning model over enumerated routes (:class:`solvers.mip_routes.RouteModel`)."""

ROUTE_ENUMERATION_SHARE = 0.5
ROUTE_NONZEROS_PER_S = 10_000
"""The route model is given up when its constraint matrix has more nonzeros than this times the
seconds left: HiGHS's MIP set-up (before the root LP) ignores its time limit and took about 21,000
nonzeros per second at load 3 (1.6M nonzeros, 76 s), so half that rate keeps the command in its limit."""
"""The route model is given up (for the arc model) past MAX_ROUTE_COLUMNS routes or when
enumerating them takes more than ROUTE_ENUMERATION_SHARE of the time left."""

AUTO_PHASES = (("bigm", 0.25), ("both", 0.75))
"""``timing="auto"``: big-M first (fast proofs, good plans), then, with the cap of the better
incumbent, both row sets for the rest of the time (stronger bounds)."""

TIME_MARGIN_S = 0.05
"""Seconds kept back from the budget for extraction and evaluation."""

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
                except TooManyRoutes as exc:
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

    def _phase(self, ci: CompiledInstance, run: _Run, timing: str, deadline: float, budget: Budget,
               seed: int, enumeration_deadline: float | None = None) -> None:
        """Build the model for the current incumbent and solve it (with tangent rounds) until the deadline."""
        import highspy

        best = run.best
        f_cap = math.inf if best is None else best.objective + _tol(best.objective)
        if timing == "routes":
            model = RouteModel(ci, f_cap, self.max_route_columns,
                                deadline if enumeration_deadline is None else enumeration_deadline)
        else:
            model = ArcModel(ci, f_cap, timing)
        run.exact = model.exact
        R = model.R
        if timing == "routes" and len(R.row_value) > ROUTE_NONZEROS_PER_S * max(0.0, deadline - time.monotonic()):
            # HiGHS sets a MIP up without polling its clock or its interrupt callbacks: a route model
            # of 1.6M nonzeros (tuning-small-09) spent 76 s before its root LP under a 14 s limit.
            raise TooManyRoutes(f"{len(R.row_value):,} route-model nonzeros, more than HiGHS sets up in the "
                                f"time left ({ROUTE_NONZEROS_PER_S:,} per second)")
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
        _interrupt_at(h, min(deadline, budget.deadline - TIME_MARGIN_S))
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
        group = [b for b in range(a, len(routes)) if b == a or interchangeable(inst, a, b)]
        placed.update(group)
        for b, r in zip(group, sorted((routes[b] for b in group), key=lambda r: (not r, r[0] if r else 0))):
            routes[b] = r
    routes_t = tuple(tuple(r) for r in routes)
    return ev if routes_t == tuple(tuple(r) for r in ev.routes) else evaluate(ci, routes_t)


def _root_capacity_cuts(h, model: ArcModel, rounds: int) -> int:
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


def _interrupt_at(h, deadline: float) -> None:
    """Stop HiGHS at ``deadline`` (``time.monotonic()``) through its interrupt callbacks.

    HiGHS checks its own ``time_limit`` only at some points of a MIP solve: on
    a route model of a few thousand columns one run went 66 s past a 14 s limit
    (tuning-small-09). Its simplex, IPM and MIP interrupt callbacks are polled
    far more often, so the deadline is enforced there as well.
    """

    def stop(event) -> None:
        if time.monotonic() > deadline:
            event.interrupt()

    h.cbSimplexInterrupt += stop
    h.cbIpmInterrupt += stop
    h.cbMipInterrupt += stop


def _add_row(h, terms: dict[int, float], lower: float) -> None:
    h.addRow(lower, math.inf, len(terms), np.array(list(terms), dtype=np.int32), np.array(list(terms.values())))


def _add_tangents(h, model: ArcModel, ev: Evaluation) -> int:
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
          command: str = "", only: list[str] | None = None, solver: MipSolver | None = None) -> list[dict]:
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
        fh.write(f"# date: {datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds')}\n")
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
