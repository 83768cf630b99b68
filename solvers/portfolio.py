"""The search stages of the hybrid that need no policy: local-search portfolio, CP-SAT, LNS turns.

:class:`SearchPortfolio` takes the starts a caller has (in the ``hybrid``
solver, :mod:`rl.hybrid`: the rule, the policy's rollouts and the QP plan)
and improves the incumbent (:class:`Incumbent`) within ``budget.remaining()``:

1. **Local search** (switch ``ls``, :func:`solvers.local_search.improve`:
   relocate / swap / 2-opt* / or-opt with a batched evaluator, never worse):
   a portfolio of slices (:data:`PORTFOLIO_SHARE` of the time left in all,
   at least :data:`PORTFOLIO_MIN_S` each, so only the best starts when time
   is short, at most :data:`PORTFOLIO_MAX_STARTS`) from the best distinct
   starts, as its outcome varies with the start and its random moves more
   than the starts' objectives say. The first start (the caller's rule plan)
   is always one of them when two or more run, drawing from the ``ls``
   solver's random stream; with one start no slice runs, and the search that
   follows from it is the ``ls`` solver's own. Then local search goes on from
   the incumbent to the end of the budget, or, with LNS on, taking turns
   with CP-SAT, from the incumbent and from the portfolio's runner-up (an
   elite start; when a turn from either yields a new incumbent, the other
   plan becomes the elite).
2. **CP-SAT** (switch ``mip``, :class:`solvers.cpsat.CpSatSolver`, always
   hinted with the current plan through ``hint_routes``).

   * Instances of at most :data:`FULL_MAX_TASKS` tasks (or one AGV): one
     solve of the *whole* instance. By default (``together``) one local
     search, the ``ls`` solver's own (the rule plan, its random stream),
     runs through the whole budget, and CP-SAT, hinted with that search's
     best so far, takes :data:`FULL_SHARE` of the time left while the
     search pauses, once the search has converged (``turn``; or beside it
     with one worker fewer: ``together="beside"``); a proof ends the search
     (:meth:`SearchPortfolio._whole_together`). Measured at 2 s on the
     tuning suites (``benchmarks/whole-beside``): a slice, a solve and a new
     search ended above ``ls``, whose one search reaches nearly every
     optimum; beside it, CP-SAT's Python model build and the OR-Tools
     import slowed the search more than the second core gave. Otherwise (``together=False``, or a deterministic budget):
     a local-search slice, one solve hinted with the incumbent, with
     :data:`FULL_SHARE` of the time left (all of it without local search),
     then local search from the incumbent. ``optimal`` with
     its bound is reported only from that proof on the full instance when
     the incumbent is no worse than CP-SAT's plan.
   * Larger ones: large-neighbourhood search (:mod:`solvers.lns`). A
     (neighbourhood, sub-plan) pair already tried is not tried again; after
     ``2 x len(strategies)`` failures in a row the neighbourhood grows (one
     AGV more, two tasks more, up to :data:`solvers.lns.MAX_FREE_TASKS`).
     LNS and local search take turns: a burst of LNS moves
     (:data:`LNS_BURST_SHARE` of the time limit), then a local-search slice
     :data:`LS_LNS_RATIO` times as long from the incumbent or the elite.
     ``stats["lns"]`` counts tries, accepted moves and gain per strategy.
   * above :data:`LNS_MAX_TASKS` tasks, or under ``lns_min_limit_s`` seconds
     of time limit (the ``hybrid`` solver: :data:`LNS_MIN_LIMIT_S`), with
     local search on, there is no LNS: local search runs uninterrupted
     (measured on 1000 tasks at 10 s: 4-6x lower than with LNS turns);
   * OR-Tools takes 0.5-1.2 s to import on the loaded 2-core machine: with
     at least :data:`BACKGROUND_IMPORT_MIN_S` seconds left, :meth:`start`
     imports it in a background thread (call it before the caller's own
     stages); otherwise CP-SAT is not started with less than
     :data:`MIN_MIP_S` seconds left before the import (then local search
     takes the time). ``stats["ortools_import_s"]`` /
     ``["ortools_import_wait_s"]`` say what it cost.

Every plan is ranked by :func:`hybrid_sched.evaluator.plan_key`, the one
ranking rule. :meth:`SearchPortfolio.run` returns the proof it found:
``("optimal", bound)``, ``("infeasible", None)`` (CP-SAT proved the *full*
instance infeasible) or ``("", None)``; ``stats["stop_reason"]`` is set to
``optimal``, ``infeasible``, ``iterations`` (``budget.iterations`` LNS
moves) or ``exhausted`` when one of those ended the search.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate, plan_key
from solvers.base import Budget
from solvers.incumbent import Incumbent, Routes, as_plan
from solvers.lns import MAX_FREE_TASKS, STRATEGIES, cpsat_solve
from solvers.lns import search as lns_search
from solvers.local_search import improve

logger = logging.getLogger(__name__)

RESERVE_S = 0.02
"""Seconds kept back from the budget for building the solution (the ``ls`` solver's reserve: 0.05 cost the
hybrid's local search a tenth of its time at a 1 s limit on a loaded machine)."""
MIN_SUBSOLVE_S = 0.1
"""No CP-SAT sub-solve is started with less time than this left."""
FULL_MAX_TASKS = 14
"""Instances of at most this many tasks get one hinted CP-SAT solve of the whole instance
(``solvers.cpsat.ROUTE_MAX_TASKS``: its route model proves most of them within a second or two)."""
IMPORT_POLL_S = 0.2
"""Local-search turns while OR-Tools imports in the background before a whole-instance solve (seconds):
waiting for the import instead left a loaded machine idle for a second of a 2 s limit."""
LOADED_PER_CPU = 2.0
"""A load average above this per core counts as a loaded machine: there OR-Tools took 1-10 s to import
(0.5 s quiet) and its extension loading holds the interpreter lock for up to seconds (a local-search
batch beside it ran 5 s past its deadline), so with less than BACKGROUND_IMPORT_MIN_S left it is not
imported and local search takes the time."""
MIN_MIP_S = 1.0
"""CP-SAT is not started with less than this many seconds left while OR-Tools is not yet imported."""
BACKGROUND_IMPORT_MIN_S = 4.0
"""OR-Tools is imported in a background thread only with at least this many seconds left."""
PORTFOLIO_MIN_S = 0.4
"""Shortest local-search slice of the portfolio: fewer starts (the best ones) when time is short."""
PORTFOLIO_SHARE = 0.3
"""Share of the time left for the local-search slices from the distinct starts."""
PORTFOLIO_MAX_STARTS = 3
"""Most starts of the portfolio: the best, the rule plan (the ``ls`` solver's start), the next best."""
PORTFOLIO_WHOLE_MAX_S = 3.0
"""Seconds at most of the portfolio before a whole-instance CP-SAT solve (<= FULL_MAX_TASKS tasks): the
proof comes from CP-SAT, so a long limit (``--time-limit 1e9``) does not hold it back (3 s: the share of a
10 s limit is 2.7 s)."""
FULL_SHARE = 0.6
"""With local search on, share of the time left for the whole-instance CP-SAT solve (the rest goes
to local search when it does not prove optimality)."""
TURN_STALL_SHARE = 0.15
"""CP-SAT's turn in the pause of the one local search comes once the search has found no new best in this share
of the time left at its start, counted in the search thread's CPU seconds (:meth:`SearchPortfolio._whole_together`)."""
TURN_LATEST_SHARE = 0.6
"""... and at the latest after this share of it, unless the search had less than :data:`TURN_CONTENDED_SHARE` of a
core until then (then only once it has converged)."""
TURN_CONTENDED_SHARE = 0.5
"""Below this share of a core (the search thread's CPU time over the wall time) the machine counts as loaded. On the
quiet machine the search has about 0.73 of a core while OR-Tools imports beside it (the import holds the GIL)."""
CPSAT_MARGIN_S = 0.05
"""Kept back from a CP-SAT solve's time (it can overrun its limit by its extraction)."""
LNS_BURST_SHARE = 0.06
"""Share of the time limit one burst of LNS moves takes before local search has its turn."""
LS_LNS_RATIO = 1.5
"""A local-search turn lasts this many times an LNS burst."""
LNS_MAX_TASKS = 500
"""Above this many tasks (with local search on) no LNS: local search runs uninterrupted."""
LNS_MIN_LIMIT_S = 20.0
"""The ``hybrid`` solver's ``lns_min_limit_s``: under this time limit (with local search on, above
FULL_MAX_TASKS tasks) no LNS, local search runs uninterrupted. Measured (benchmarks/hybrid-ablation, 50
and 200 tasks, 10 s): without the LNS turns the hybrid ended lower on 9 of 15 instances, higher on 1
(Wilcoxon p = 0.006); at 60 s on 200-1000 tasks the hybrid with LNS turns beat ls on 6 of 7
(benchmarks/hybrid-final/large-60s)."""
DETERMINISTIC_LS_BATCHES = 500
"""With ``Budget.deterministic``: scored batches of each local-search slice (a clock-free stop, so the
same seed gives the same plan on a loaded machine; the clock still ends a slice that runs past it)."""
DETERMINISTIC_STARTS = 4
"""With ``Budget.deterministic``: portfolio starts kept (otherwise sized by the time left)."""
MAX_SUBSOLVE_S = 1.0
"""Longest time one LNS sub-solve may take."""
TIMELINE_MAX = 12
"""Most entries of ``stats["timeline"]``."""

class Timeline:
    """``stats["timeline"]``: (stage, seconds since ``t0``, incumbent objective) when the incumbent improved.

    The first three marks are always kept, then only improvements, at most
    :data:`TIMELINE_MAX` entries (the bench keeps a cell's stats only while their JSON is short).
    """

    def __init__(self, entries: list, best: Incumbent, t0: float) -> None:
        self.entries, self.best, self.t0 = entries, best, t0

    def __call__(self, stage: str) -> None:
        timeline = self.entries
        if not timeline or self.best.ev.objective < timeline[-1][2] or len(timeline) < 3:
            if len(timeline) >= TIMELINE_MAX:
                del timeline[1]
            timeline.append((stage, round(time.perf_counter() - self.t0, 4), float(self.best.ev.objective)))


def machine_loaded() -> bool:
    """Whether the 1-minute load average is above :data:`LOADED_PER_CPU` per core (False where unknown)."""
    try:
        return os.getloadavg()[0] > LOADED_PER_CPU * (os.cpu_count() or 1)
    except OSError:
        return False


def _import_cp_model() -> None:
    try:
        import ortools.sat.python.cp_model  # noqa: F401

        import solvers.cpsat  # noqa: F401  (its models: imported here, not on the clock of the first solve)
    except Exception:  # reported when CP-SAT is first used
        logger.exception("portfolio: importing OR-Tools failed")


def _local_search():
    """``solvers.local_search.improve`` (imported with this module: a bench cell imports the solver's module
    before its clock starts, as it does for the ``ls`` solver)."""
    return improve


class SearchPortfolio:
    """Local-search portfolio, whole-instance CP-SAT and LNS turns (see the module docstring).

    Parameters
    ----------
    ls, mip
        The switches: local search, CP-SAT (whole instance or LNS).
    neighbourhood
        Initial number of AGVs in an LNS neighbourhood.
    free_tasks
        Initial number of tasks an LNS move frees (grows up to :data:`MAX_FREE_TASKS`).
    strategies
        LNS neighbourhood strategies taken in turn (a subset of :data:`STRATEGIES`).
    lns_min_limit_s
        Under this time limit no LNS turns (with local search on, above :data:`FULL_MAX_TASKS` tasks;
        the ``hybrid`` solver passes :data:`LNS_MIN_LIMIT_S`).
    together
        On an instance CP-SAT solves whole (not deterministic): one local search through the whole budget with
        CP-SAT's solve in a pause of it (True) or beside it (``"beside"``, with two workers or more)
        (:meth:`_whole_together`); False: a local-search slice, CP-SAT, then a new local search from the
        incumbent.
    turn
        With ``together`` (the pause), when CP-SAT's turn comes: ``"stall"`` once the search has found no new
        best for :data:`TURN_STALL_SHARE` of the time (at the latest after :data:`TURN_LATEST_SHARE`),
        ``"share"`` after :data:`PORTFOLIO_SHARE` of it.
    selector, log
        The LNS move selector (a name of :data:`solvers.guidance.SELECTORS` or a callable ``(ci) -> Selector``;
        default the round robin) and the per-move log, both passed to :func:`solvers.lns.search`.
    """

    def __init__(self, ls: bool = True, mip: bool = True, neighbourhood: int = 2, free_tasks: int = 8,
                 strategies: tuple[str, ...] = STRATEGIES, lns_min_limit_s: float = 0.0,
                 selector="round-robin", log=None, together: bool | str = True,
                 turn: str = "stall") -> None:
        if neighbourhood < 1:
            raise ValueError(f"neighbourhood: must be >= 1, got {neighbourhood}")
        if not 1 <= free_tasks <= MAX_FREE_TASKS:
            raise ValueError(f"free_tasks: must be in [1, {MAX_FREE_TASKS}], got {free_tasks}")
        strategies = tuple(strategies)
        if not strategies or any(s not in STRATEGIES for s in strategies):
            raise ValueError(f"strategies: must be a non-empty subset of {STRATEGIES}, got {strategies}")
        self.use_ls, self.use_mip = bool(ls), bool(mip)
        self.lns_min_limit_s = float(lns_min_limit_s)
        self.neighbourhood, self.free_tasks, self.strategies = int(neighbourhood), int(free_tasks), strategies
        self.selector, self.log = selector, log
        self.together = together if together == "beside" else bool(together)
        if turn not in ("stall", "share"):
            raise ValueError(f"turn: must be 'stall' or 'share', got {turn!r}")
        self.turn = turn
        self._importer: threading.Thread | None = None
        self._elite: Routes | None = None

    def new_stats(self) -> dict:
        """The counters :meth:`run` fills (``lns`` per strategy); merge them into the solver's stats."""
        return {"lns": {s: {"tries": 0, "accepted": 0, "gain": 0.0} for s in self.strategies}}

    def whole(self, ci: CompiledInstance) -> bool:
        """Whether CP-SAT gets the whole instance (at most :data:`FULL_MAX_TASKS` tasks, or one AGV)."""
        return self.use_mip and (ci.num_tasks <= FULL_MAX_TASKS or ci.num_agvs <= 1)

    def lns_off(self, ci: CompiledInstance, budget: Budget) -> str:
        """Why local search takes the LNS turns' time on an instance too large for one CP-SAT solve ('' if not)."""
        if not self.use_mip or self.whole(ci) or not self.use_ls:
            return ""
        if ci.num_tasks > LNS_MAX_TASKS:
            return f"LNS off above {LNS_MAX_TASKS} tasks: local search takes the time"
        if budget.time_limit_s < self.lns_min_limit_s:
            return f"LNS off under a {self.lns_min_limit_s:g} s limit: local search takes the time"
        return ""

    def start(self, ci: CompiledInstance, budget: Budget) -> None:
        """Start importing OR-Tools in the background when CP-SAT will run.

        Always for a whole-instance solve (CP-SAT proves those: it is not skipped because the import
        would not fit after the caller's own stages), else only with ample time left.
        """
        self._importer = None
        ample = budget.remaining() > BACKGROUND_IMPORT_MIN_S
        if (self.use_mip and not self.lns_off(ci, budget)
                and "ortools.sat.python.cp_model" not in sys.modules
                and (ample or (self.whole(ci) and not machine_loaded()))):
            # measured: the main thread keeps ~85 % of its speed beside the import. Not a daemon (an
            # interpreter exiting mid-import can abort); the CLI and the bench workers end with os._exit.
            self._importer = threading.Thread(target=_import_cp_model, name="portfolio-ortools-import")
            self._importer.start()

    def run(self, ci: CompiledInstance, budget: Budget, seed: int, best: Incumbent, stats: dict,
            mark: Callable[[str], None], starts: list, pref=None, rng=None) -> tuple[str, float | None]:
        """Improve ``best`` from ``starts`` (plans; the incumbent among them) until the budget ends.

        ``pref`` (``(n, m)`` AGV preferences per task, or None) guides the
        ``confidence`` LNS strategy. Returns the proof (see the module docstring).
        """
        rng = np.random.default_rng(seed) if rng is None else rng
        self._elite = None
        improve = _local_search() if self.use_ls else None
        if self.use_ls and improve is None:
            stats["errors"].append("local search: solvers.local_search is not available")
        if self.whole(ci):
            if self.together and improve is not None and self.use_mip and not budget.deterministic:
                return self._whole_together(ci, improve, starts, budget, seed, best, stats, mark, rng)
            if improve is not None:
                self._portfolio(ci, improve, starts, budget, rng, best, stats, PORTFOLIO_WHOLE_MAX_S)
                mark("ls")
            proof: tuple[str, float | None] = ("", None)
            tried = False
            while budget.remaining() > RESERVE_S + MIN_SUBSOLVE_S:
                importing = self._importer is not None and self._importer.is_alive()
                if not tried and (not importing or improve is None):
                    tried = True  # OR-Tools is there (or nothing else can use the time): CP-SAT's one solve
                    if self.ortools_ready(budget, stats):
                        proof = self.full(ci, budget, seed, best, stats, mark)
                        if proof[0]:
                            return proof
                    continue
                if improve is None:
                    break
                # local search while OR-Tools imports (short turns, so that CP-SAT starts soon after the
                # import), then all the time CP-SAT left
                left = budget.remaining() - RESERVE_S
                self.ls(ci, improve, best.routes, budget, rng, best, stats,
                        1.0 if tried else min(1.0, IMPORT_POLL_S / max(left, 1e-9)))
                mark("ls")
                if tried:
                    break
            if not tried:
                stats["mip"] = "not started: OR-Tools was still importing when the time ran out"
            return proof
        if improve is not None:
            rng = self._portfolio(ci, improve, starts, budget, rng, best, stats, seed=seed)
            mark("ls")
        off = self.lns_off(ci, budget) if improve is not None else ""
        if off:
            # measured: on 1000 tasks at 10 s local search alone ended 4-6x lower than with LNS turns,
            # which cut its runs short; on 50-200 tasks at 10 s see LNS_MIN_LIMIT_S
            stats["mip"] = off
        elif (self.use_mip and improve is not None and self._importer is None
              and "ortools.sat.python.cp_model" not in sys.modules):
            # an import now (0.5-1.2 s) would take what local search gains most from
            stats["mip"] = f"LNS not started: OR-Tools not imported, under {BACKGROUND_IMPORT_MIN_S:g} s at the start"
        elif self.use_mip and self.ortools_ready(budget, stats):
            return self.lns(ci, budget, seed, best, stats, pref, rng, improve, mark)
        if improve is not None:
            self.ls(ci, improve, best.routes, budget, rng, best, stats, 1.0)
            mark("ls")
            if not self.use_mip and budget.deterministic and budget.remaining() > RESERVE_S:
                stats["stop_reason"] = "iterations"  # every slice ended on its batch cap, not the clock
        return ("", None)

    def _whole_together(self, ci, improve, starts, budget: Budget, seed: int, best: Incumbent, stats: dict,
                        mark, rng) -> tuple[str, float | None]:
        """One local search from start to end of the budget, and CP-SAT's one whole-instance solve during it.

        The local search is the ``ls`` solver's (from the first start, the caller's rule plan, with the same
        random stream), run in a thread to the end of the budget. By default the search pauses, between two of
        its batches, while CP-SAT (all the budget's workers) takes :data:`FULL_SHARE` of the time left, then
        goes on where it stopped; the turn comes (``turn="stall"``) when OR-Tools is in and the search has
        converged (no new best in :data:`TURN_STALL_SHARE` of the time, in its own CPU seconds), at the latest
        after :data:`TURN_LATEST_SHARE` of it unless the search has had less than :data:`TURN_CONTENDED_SHARE`
        of a core (``turn="share"``: after :data:`PORTFOLIO_SHARE`). With ``together="beside"`` and two
        workers or more (or 0: all cores) CP-SAT solves beside the search instead, with one worker fewer,
        from when OR-Tools is in to the end of the budget (its solve releases the GIL). CP-SAT is hinted
        with the search's best so far; a proof (``optimal``, ``infeasible``) ends the search.
        """
        own = as_plan(starts[0]) if starts else best.routes
        for other in starts[1:]:
            best.offer(ci, other, "start")
        beside = self.together == "beside" and budget.workers != 1
        latest = [own]  # local search's best so far: CP-SAT's hint
        cpu_start = [0.0]  # the search thread's CPU clock when it started
        cpu = [0.0]  # its CPU seconds so far (read here: how contended its core is)
        improved = [0.0]  # its CPU seconds when it last found a new best
        proved, may_run, parked = threading.Event(), threading.Event(), threading.Event()
        may_run.set()
        result: dict = {}

        def on_best(routes) -> None:
            latest[0] = routes
            improved[0] = time.thread_time() - cpu_start[0]

        def gate() -> bool:  # asked by the search before each batch: park while CP-SAT has the core
            cpu[0] = time.thread_time() - cpu_start[0]
            if not may_run.is_set():
                parked.set()
                may_run.wait()
                parked.clear()
            return proved.is_set()

        def search() -> None:
            cpu_start[0] = time.thread_time()
            try:
                result["out"] = improve(ci, own, start + max(0.0, budget.remaining() - RESERVE_S), rng,
                                        stop=gate, on_best=on_best)
            except Exception as exc:  # the incumbent stands; say what failed
                logger.exception("portfolio: local search failed on %s", ci.instance.name)
                result["error"] = f"local search: {type(exc).__name__}: {exc}"

        start = time.monotonic()
        thread = threading.Thread(target=search, name="portfolio-ls")
        thread.start()
        sol = None
        try:
            if not beside:  # the search's first part (and the import's time) before CP-SAT's turn
                left = max(0.0, budget.remaining() - RESERVE_S)
                if self.turn == "stall":
                    # CP-SAT's turn once the search has found nothing new in TURN_STALL_SHARE of the time, counted
                    # in its own CPU seconds (it has converged; on a loaded machine wall seconds pass without a
                    # batch), at the latest after TURN_LATEST_SHARE unless it had less than TURN_CONTENDED_SHARE
                    # of a core so far (a loaded machine): then only once it has converged (benchmarks/whole-beside)
                    latest_at = start + TURN_LATEST_SHARE * left
                    while thread.is_alive() and cpu[0] - improved[0] < TURN_STALL_SHARE * left:
                        now = time.monotonic()
                        if now >= latest_at and cpu[0] >= TURN_CONTENDED_SHARE * (now - start):
                            break
                        thread.join(timeout=0.01)
                    stats["cpsat_turn_s"] = round(time.monotonic() - start, 4)
                    stats["search_cpu_share"] = round(cpu[0] / max(1e-9, time.monotonic() - start), 3)
                else:
                    thread.join(timeout=PORTFOLIO_SHARE * left)
            if self.ortools_ready(budget, stats):  # also when the search ended early (it stalled): the proof
                time_s = budget.remaining() - RESERVE_S - CPSAT_MARGIN_S
                if not beside and thread.is_alive():  # as the serial path's solve: the search goes on after it
                    time_s = max(min(time_s, 3 * MIN_SUBSOLVE_S), FULL_SHARE * time_s)
                    may_run.clear()
                    while not parked.wait(0.002) and thread.is_alive():
                        pass
                if time_s >= MIN_SUBSOLVE_S:
                    # beside the search one worker fewer; in its pause (or after it ended) all of them
                    workers = budget.workers - 1 if beside and budget.workers >= 2 and thread.is_alive() \
                        else budget.workers
                    sub = Budget(time_limit_s=time_s, deadline=time.monotonic() + time_s, workers=workers,
                                 deterministic=False)
                    sol = cpsat_solve(ci, sub, time_s, seed, latest[0])
                    if sol.status in ("optimal", "infeasible"):
                        proved.set()
                else:
                    stats["mip"] = "not started: no time left after importing OR-Tools"
        except BaseException:  # an error or Ctrl-C here: end the search at its next batch, not at its deadline
            proved.set()
            raise
        finally:
            may_run.set()
            thread.join()
        rec = stats.setdefault("ls", {"slices": 0, "accepted": 0, "seconds": 0.0})
        rec["slices"] += 1
        rec["seconds"] = round(rec["seconds"] + time.monotonic() - start, 4)
        if "error" in result:
            stats["errors"].append(result["error"])
        elif best.offer(ci, result["out"], "ls"):
            rec["accepted"] += 1
        mark("ls")
        stats["whole"] = "beside" if beside else "paused"
        if sol is None:
            return ("", None)
        return self._full_outcome(ci, sol, best, stats, mark)

    def _portfolio(self, ci, improve, starts, budget: Budget, rng, best: Incumbent, stats: dict,
                   max_s: float | None = None, seed: int | None = None):
        """A local-search slice from each of the best distinct starts (``max_s`` seconds at most in all);
        the runner-up becomes the elite. Returns the random generator to go on with.

        The best start always runs; with two slices or more the first of ``starts`` (the caller's rule
        plan) runs too, and with ``seed`` its slice draws from ``default_rng(seed)``: the ``ls`` solver's
        own start and random stream, so that the search ``ls`` would make is one of the arms. With
        ``seed`` and one start only, no slice runs: the caller's local search from the incumbent is the
        whole search (a slice and a restart would cut it in two); the generator returned is then the
        ``ls`` solver's stream when that start is the rule plan, and the same after the rule plan's arm
        made the incumbent.
        """
        distinct = list(dict.fromkeys(as_plan(c) for c in starts))
        own = distinct[0] if distinct else None
        if seed is not None and len(distinct) == 1 and not budget.deterministic:  # nothing to choose from
            stats["portfolio_starts"] = 1
            self._elite = None
            return np.random.default_rng(seed)
        total = PORTFOLIO_SHARE * max(0.0, budget.remaining() - RESERVE_S)
        if max_s is not None:
            total = min(total, max_s)
        # each slice at least PORTFOLIO_MIN_S (shorter ones gain less than one longer run): the best starts first
        keep = max(1, min(len(distinct), PORTFOLIO_MAX_STARTS, int(total / PORTFOLIO_MIN_S)))
        if budget.deterministic:  # not sized by the clock: the same starts on any machine
            keep = min(len(distinct), DETERMINISTIC_STARTS)
        ranked = sorted(distinct, key=lambda r: plan_key(evaluate(ci, r)))
        chosen = ranked[:1] + ([own] if keep >= 2 and own != ranked[0] else [])
        chosen += [r for r in ranked[1:] if r not in chosen][:keep - len(chosen)]
        stats["portfolio_starts"] = len(chosen)
        own_rng = np.random.default_rng(seed) if seed is not None else rng
        if seed is not None and len(chosen) == 1:
            self._elite = None
            return own_rng if chosen[0] == own else rng
        per = total / max(1, len(chosen))
        results = []
        lead = rng
        for routes in chosen:
            left = budget.remaining() - RESERVE_S
            if left <= 0:
                break
            before = best.routes
            arm_rng = own_rng if routes == own else rng
            out = self.ls(ci, improve, routes, budget, arm_rng, best, stats, min(1.0, per / left))
            if out is not None:
                results.append(as_plan(out))
                if best.routes != before:
                    lead = arm_rng  # the arm that made the incumbent: the search goes on with its stream
        # the runner-up of the portfolio stays an elite start: later local-search turns alternate
        # between the incumbent and it (a start that converges slower can end in a better basin)
        others = sorted((r for r in set(results) if r != best.routes), key=lambda r: plan_key(evaluate(ci, r)))
        self._elite = others[0] if others else None
        return lead

    def ortools_ready(self, budget: Budget, stats: dict) -> bool:
        """Import OR-Tools' CP-SAT when there is time for it and a solve after it (timed in stats).

        A background import is waited for (within the budget); without one, the import is made here
        with at least :data:`MIN_MIP_S` seconds left (:data:`BACKGROUND_IMPORT_MIN_S` on a loaded machine).
        """
        importer = self._importer
        if importer is not None:
            start = time.monotonic()
            importer.join(timeout=max(0.0, budget.remaining() - RESERVE_S - MIN_SUBSOLVE_S))
            stats["ortools_import_wait_s"] = round(time.monotonic() - start, 4)
            if importer.is_alive():
                stats["mip"] = "not started: OR-Tools was still importing"
                return False
        if "ortools.sat.python.cp_model" not in sys.modules:
            if budget.remaining() < MIN_MIP_S + RESERVE_S:
                stats["mip"] = f"not started: less than {MIN_MIP_S:g} s left before importing OR-Tools"
                return False
            if machine_loaded() and budget.remaining() < BACKGROUND_IMPORT_MIN_S:
                stats["mip"] = "not started: the machine is loaded and the import would take the time left"
                return False
            start = time.monotonic()
            import ortools.sat.python.cp_model  # noqa: F401  (0.5 s, more on a loaded machine)

            stats["ortools_import_s"] = round(time.monotonic() - start, 4)
        if budget.remaining() < RESERVE_S + 2 * MIN_SUBSOLVE_S:
            stats["mip"] = "not started: no time left after importing OR-Tools"
            return False
        return True

    def ls(self, ci, improve, routes, budget: Budget, rng, best: Incumbent, stats: dict, share: float):
        """One local-search slice from ``routes`` (``share`` of the time left), offered to ``best``; its plan."""
        left = budget.remaining() - RESERVE_S
        if left <= 0:
            return None
        rec = stats.setdefault("ls", {"slices": 0, "accepted": 0, "seconds": 0.0})
        start = time.monotonic()
        if budget.deterministic:  # the batch cap ends the slice; the clock only at the deadline
            out = improve(ci, routes, start + left, rng, max_iters=DETERMINISTIC_LS_BATCHES)
        else:
            out = improve(ci, routes, start + share * left, rng)
        rec["slices"] += 1
        rec["seconds"] = round(rec["seconds"] + time.monotonic() - start, 4)
        if best.offer(ci, out, "ls"):
            rec["accepted"] += 1
        return out

    def full(self, ci, budget: Budget, seed: int, best: Incumbent, stats: dict, mark) -> tuple[str, float | None]:
        """One CP-SAT solve of the whole instance, hinted with the incumbent; its proof if any."""
        left = budget.remaining() - RESERVE_S - CPSAT_MARGIN_S
        # local search goes on after an unproven solve (when CP-SAT proves, it proves fast)
        time_s = left if not self.use_ls else max(min(left, 3 * MIN_SUBSOLVE_S), FULL_SHARE * left)
        if time_s < MIN_SUBSOLVE_S:
            return ("", None)
        sol = cpsat_solve(ci, budget, time_s, seed, best.routes)
        return self._full_outcome(ci, sol, best, stats, mark)

    def _full_outcome(self, ci, sol, best: Incumbent, stats: dict, mark) -> tuple[str, float | None]:
        """Offer a whole-instance CP-SAT solution to ``best``; its proof if any (and the stop reason)."""
        stats["full"] = {"status": sol.status, "objective": sol.objective, "bound": sol.bound,
                         "schedule_from": sol.stats.get("schedule_from")}
        if sol.routes is not None:
            best.offer(ci, sol.routes, "cpsat")
        mark("cpsat")
        if sol.status == "infeasible":
            stats["stop_reason"] = "infeasible"
            return ("infeasible", None)
        if (sol.status == "optimal" and sol.bound is not None and best.ev.is_valid
                and best.ev.objective <= sol.objective + 1e-9 * max(1.0, abs(sol.objective))):
            stats["stop_reason"] = "optimal"
            return ("optimal", float(sol.bound))
        return ("", None)

    def lns(self, ci, budget: Budget, seed: int, best: Incumbent, stats: dict, pref, rng, improve,
            mark) -> tuple[str, float | None]:
        """LNS moves in bursts (:func:`solvers.lns.search`, round robin), local-search turns between them, until
        the budget ends; when no new neighbourhood is left, local search takes all the time left."""
        slice_s = max(MIN_SUBSOLVE_S, min(MAX_SUBSOLVE_S, 0.1 * budget.time_limit_s))
        # local search and CP-SAT take turns: a burst of LNS moves, then a local-search slice
        # LS_LNS_RATIO times as long (measured: local search gains more per second on 50-1000 tasks)
        lns_burst = max(2 * MIN_SUBSOLVE_S, LNS_BURST_SHARE * budget.time_limit_s)
        turns = [0]

        def ls_turn(rest: bool) -> None:
            """A local-search turn from the incumbent or, every other turn, the elite; ``rest``: all the time left."""
            left = budget.remaining() - RESERVE_S
            if left <= 0:
                return
            elite = self._elite
            turns[0] += 1
            from_elite = elite is not None and turns[0] % 2 == 0 and not rest
            before = best.routes
            out = self.ls(ci, improve, elite if from_elite else best.routes, budget, rng, best, stats,
                          1.0 if rest else min(1.0, LS_LNS_RATIO * lns_burst / left))
            if out is not None:
                out = as_plan(out)
                if best.routes != before:  # a new incumbent: the old one becomes the elite
                    self._elite = before if from_elite else elite
                elif from_elite:
                    self._elite = out
            mark("ls")

        selector = self.selector(ci) if callable(self.selector) else self.selector
        reason = lns_search(ci, budget, seed, best, stats, rng, selector=selector, pref=pref,
                            strategies=self.strategies, agvs=self.neighbourhood, free=self.free_tasks,
                            slice_s=slice_s, burst_s=lns_burst, ls_turn=ls_turn if improve is not None else None,
                            mark=mark, reserve_s=RESERVE_S, min_subsolve_s=MIN_SUBSOLVE_S, log=self.log)
        if reason == "iterations" or (reason == "exhausted" and improve is None):
            stats["stop_reason"] = reason  # with local search, an exhausted LNS handed it the rest of the time
        mark("lns")
        return ("", None)
