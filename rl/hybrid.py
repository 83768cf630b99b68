"""The ``hybrid`` solver: policy proposals, QP repair, local search and CP-SAT neighbourhood search.

An anytime pipeline, all of it within ``budget.remaining()`` (a valid schedule
exists from the first milliseconds; every later stage only replaces the
incumbent by a plan the evaluator scores better, valid before invalid):

1. **Rule.** The shortest-distance-first schedule is the first incumbent, and
   what is returned if anything later fails (the exception is logged and
   recorded in ``stats["errors"]``; the best incumbent so far is kept).
2. **Proposals** (switch ``policy``). The IPPO policy, in numpy
   (:func:`rl.np_policy.load_policy`, no torch import) when that module is
   there, else the torch agent (only with :data:`MIN_TORCH_BUDGET_S` seconds
   left: importing torch costs 2-6 s), decodes one greedy and ``samples``
   sampled rollouts in one batch (:func:`rl.decode.decode`), within
   :data:`POLICY_SHARE` of the time left; it is skipped when loading it
   (:data:`POLICY_LOAD_S`) plus the estimated greedy rollout
   (:data:`GREEDY_S_BASE` + :data:`GREEDY_S_PER_TASK2` ``n^2``) would not
   fit, and ``K`` shrinks to what the time after the greedy rollout affords
   (:func:`samples_per_greedy`). The per-task AGV preferences
   ``P[j, a]`` are the frequencies with which task ``j`` went to AGV ``a``
   across the finished rollouts (the policy's action probabilities are
   conditional on a partial plan, so these are the marginals of its
   samples). Every rollout is a candidate.
3. **QP repair** (switch ``qp``, :mod:`rl.repair_qp`, OSQP). ``P`` projected
   onto the continuous relaxation with work prices, zeta-balance and
   due-capacity rows, rounded by argmax, sequenced in the order of the best
   rollout; a candidate. The slack prices of the balance and due rows are
   weighted by the checkpoint's augmented-Lagrangian multipliers when its
   JSON has them (:func:`multiplier_weights`; see there for the shipped
   model).
4. **Local search** (switch ``ls``, :func:`solvers.local_search.improve`:
   relocate / swap / 2-opt* / or-opt with a batched evaluator, never worse):
   a portfolio of slices (:data:`PORTFOLIO_SHARE` of the time left in all,
   at least :data:`PORTFOLIO_MIN_S` each, so only the best starts when time
   is short) from the distinct starts (the best rollout, the greedy rollout,
   the QP plan, the rule), as its outcome varies with the start and its
   random moves more than the starts' objectives say; then, taking turns
   with CP-SAT, from the incumbent and from the portfolio's runner-up (an
   elite start; when a turn from either yields a new incumbent, the other
   plan becomes the elite). Local search is a switch of its own, not
   part of "MIP repair", so that the ablation separates what CP-SAT adds
   from what cheap moves add.
5. **CP-SAT** (switch ``mip``, :class:`solvers.cpsat.CpSatSolver`, always
   hinted with the current plan through ``hint_routes``).

   * Instances of at most :data:`FULL_MAX_TASKS` tasks: one solve of the
     *whole* instance, hinted with the incumbent, with :data:`FULL_SHARE` of
     the time left (all of it without local search; local search takes the
     rest when it does not prove); its route model proves optimality on most
     of them, and ``optimal`` with its bound is reported only from that proof
     on the full instance when the returned plan is no worse than CP-SAT's.
   * Larger ones: large-neighbourhood search. A neighbourhood is a set of
     tasks to free: the route *suffixes* of a few AGVs (each AGV then starts
     where and when its fixed prefix ends, :func:`sub_instance`), at most
     ``free_tasks`` tasks in all, chosen around a seed task picked by one of
     three strategies taken in turn: ``confidence`` (the task whose AGV the
     policy was least sure of; its AGV and the AGVs the policy preferred
     next), ``latest`` (the AGV finishing last and the one finishing first)
     and ``random``. On the other AGVs of the set, the tasks starting after
     the seed task's start are freed (the same stretch of time). The
     sub-instance is solved by CP-SAT hinted with the current suffixes; a
     move is accepted only when the *full* plan improves under
     :func:`hybrid_sched.evaluator.evaluate` (makespan and balance are
     global). A (neighbourhood, sub-plan) pair already tried is not tried
     again; after ``2 x len(strategies)`` failures in a row the neighbourhood
     grows (one AGV more, two tasks more, up to :data:`MAX_FREE_TASKS`).
     LNS and local search take turns: a burst of LNS moves
     (:data:`LNS_BURST_SHARE` of the time limit), then a local-search slice
     :data:`LS_LNS_RATIO` times as long from the incumbent. ``stats["lns"]``
     counts tries, accepted moves and gain per strategy, so which strategy
     works can be read off a benchmark.
   * above :data:`LNS_MAX_TASKS` tasks (with local search on) there is no
     LNS: local search runs uninterrupted (measured on 1000 tasks at 10 s:
     4-6x lower than with LNS turns);
   * OR-Tools takes 0.5-1.2 s to import on the loaded 2-core machine: with
     at least :data:`BACKGROUND_IMPORT_MIN_S` seconds left it is imported in
     a background thread from the start; otherwise CP-SAT is not started
     with less than :data:`MIN_MIP_S` seconds left before the import (then
     local search takes the time). ``stats["ortools_import_s"]`` /
     ``["ortools_import_wait_s"]`` say what it cost.

Status through :func:`hybrid_sched.solution.build_solution`: ``feasible``
when the evaluator finds the plan valid, else ``unknown``; ``optimal`` (with
CP-SAT's bound) only as said above; ``infeasible`` only when CP-SAT proved
the *full* instance infeasible. ``stats["stop_reason"]`` is ``optimal``,
``infeasible``, ``iterations`` (``budget.iterations`` LNS moves),
``exhausted`` or ``time_limit``. The search scores plans with the
evaluator's objective only (what the benchmark measures).

Ablation variants (registry names): ``hybrid`` (all four switches),
``hybrid-rl`` (policy only: best of greedy + K samples), ``hybrid-rl-qp``,
``hybrid-rl-mip`` (policy + CP-SAT, no QP, no local search),
``hybrid-nols`` (policy + QP + CP-SAT) and ``hybrid-nomip`` (policy + QP +
local search).
"""

from __future__ import annotations

import importlib.util
import json
import logging
import sys
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import Evaluation, evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget

logger = logging.getLogger(__name__)

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "default"
RESERVE_S = 0.05
"""Seconds kept back from the budget for building the solution."""
MIN_SUBSOLVE_S = 0.1
"""No CP-SAT sub-solve is started with less time than this left."""
FULL_MAX_TASKS = 14
"""Instances of at most this many tasks get one hinted CP-SAT solve of the whole instance
(``solvers.cpsat.ROUTE_MAX_TASKS``: its route model proves most of them within a second or two)."""
MIN_MIP_S = 1.0
"""CP-SAT is not started with less than this many seconds left while OR-Tools is not yet imported."""
MIN_TORCH_BUDGET_S = 6.0
"""Without the numpy policy, the torch policy is loaded only with at least this many seconds left."""
POLICY_SHARE = 0.35
"""Largest share of the time left that decoding the policy's rollouts may take."""
BACKGROUND_IMPORT_MIN_S = 4.0
"""OR-Tools is imported in a background thread only with at least this many seconds left."""
POLICY_LOAD_S = 0.3
"""Estimated seconds to import the numpy policy and read the checkpoint in a fresh process (measured
0.23-0.28 s in bench cells)."""
GREEDY_S_BASE, GREEDY_S_PER_TASK2 = 0.05, 3e-5
"""Estimated seconds of one greedy rollout of the numpy policy: ``base + c n^2`` (measured on the
loaded 2-core machine: 0.04 s at 12 tasks, 0.12 s at 50, 1.0 s at 200, over 15 s at 1000)."""
def samples_per_greedy(n: int) -> float:
    """Sampled rollouts (one batch) costing about one greedy rollout's time on ``n`` tasks.

    Measured with the numpy policy on the loaded 2-core machine: 8 samples in 1.4x the greedy time
    at 12 tasks, 2.9x at 50, 5x at 200 (the batch amortises the per-step overhead less as the
    attention grows); ``max(1, 6 / (1 + n / 25))`` stays below those ratios, so the batch fits.
    """
    return max(1.0, 6.0 / (1.0 + n / 25.0))
QP_SHARE = 0.1
"""Share of the time left that OSQP may take (its ``time_limit``; setup comes on top)."""
QP_MAX_VARS = 20000
"""The QP is not built above this many allocation variables ``n x m`` (setup alone takes seconds)."""
PORTFOLIO_MIN_S = 0.4
"""Shortest local-search slice of the portfolio: fewer starts (the best ones) when time is short."""
PORTFOLIO_SHARE = 0.3
"""Share of the time left for the local-search slices from the distinct starts (rollouts, QP, rule)."""
FULL_SHARE = 0.6
"""With local search on, share of the time left for the whole-instance CP-SAT solve (the rest goes
to local search when it does not prove optimality)."""
CPSAT_MARGIN_S = 0.05
"""Kept back from a CP-SAT solve's time (it can overrun its limit by its extraction)."""
MAX_FREE_TASKS = 12
"""Most tasks one LNS move frees (below ``solvers.cpsat.ROUTE_MAX_TASKS``, so the route model runs)."""
LNS_BURST_SHARE = 0.06
"""Share of the time limit one burst of LNS moves takes before local search has its turn."""
LS_LNS_RATIO = 1.5
"""A local-search turn lasts this many times an LNS burst."""
LNS_MAX_TASKS = 500
"""Above this many tasks (with local search on) no LNS: local search runs uninterrupted."""
MAX_SUBSOLVE_S = 1.0
"""Longest time one LNS sub-solve may take."""
STRATEGIES = ("confidence", "latest", "random")
TIMELINE_MAX = 12
"""Most entries of ``stats["timeline"]``."""


def sub_instance(ci: CompiledInstance, agvs: list[int], tasks: list[int],
                 starts: list[tuple[int, float, float] | None] | None = None) -> CompiledInstance:
    """The instance restricted to ``agvs`` and ``tasks``, sharing ``ci``'s distance matrix.

    ``starts[i]``, when given, moves AGV ``agvs[i]`` to ``(key node index, available_at, distance
    already travelled)``: the state after a fixed prefix of its route (its range shrinks by that
    distance).
    """
    inst = ci.instance
    sub_agvs, keys = [], []
    for i, a in enumerate(agvs):
        agv, key = inst.agvs[a], int(ci.agv_start[a])
        state = None if starts is None else starts[i]
        if state is not None:
            key, t_free, used = state
            agv = replace(agv, start=ci.key_nodes[key], available_at=float(t_free),
                          max_distance=None if agv.max_distance is None else max(0.0, agv.max_distance - used))
        sub_agvs.append(agv)
        keys.append(key)
    sub = replace(inst, name=f"{inst.name}[lns]", agvs=tuple(sub_agvs), tasks=tuple(inst.tasks[j] for j in tasks))
    return CompiledInstance(instance=sub, key_nodes=ci.key_nodes, dist=ci.dist,
                            agv_start=np.asarray(keys, dtype=np.int64), pickup=np.asarray(ci.pickup)[tasks],
                            delivery=np.asarray(ci.delivery)[tasks])


def multiplier_weights(meta: dict | None) -> tuple[float, float]:
    """Weights of the QP's balance and due-capacity slack prices from a checkpoint's multipliers.

    ``meta["multipliers"] = {"lambda": [...], "constraints": ["balance", "tardiness", ...]}`` as
    written by :mod:`rl.train`. The weight of constraint ``c`` is ``(1 + lambda_c) / (1 +
    mean(lambda_balance, lambda_tardiness))``: all-zero multipliers (or none) give ``(1, 1)``, the
    unweighted QP; a constraint the training found harder to keep (a larger multiplier) is priced
    higher relative to the other. The shipped ``rl/models/default`` was trained with
    ``dynamic_penalty`` off: its multipliers were updated by the augmented-Lagrangian rule from the
    rollouts' violations (lambda 170.7 balance, 1896.5 tardiness) but never entered its reward, so they
    measure how often that policy broke each constraint, not prices it learned to respect.
    """
    lam = {}
    mult = (meta or {}).get("multipliers") or {}
    for name, value in zip(mult.get("constraints", ()), mult.get("lambda", ())):
        try:
            lam[str(name)] = max(0.0, float(value))
        except (TypeError, ValueError):
            continue
    bal, due = lam.get("balance", 0.0), lam.get("tardiness", 0.0)
    mean = (bal + due) / 2.0
    return (1.0 + bal) / (1.0 + mean), (1.0 + due) / (1.0 + mean)


class _Best:
    """The incumbent: valid beats invalid, then the lower objective."""

    def __init__(self) -> None:
        self.ev: Evaluation | None = None
        self.routes: tuple[tuple[int, ...], ...] | None = None
        self.source = ""

    def offer(self, ci: CompiledInstance, routes, source: str) -> bool:
        routes = tuple(tuple(int(j) for j in r) for r in routes)
        ev = evaluate(ci, routes)
        if self.ev is not None and (self.ev.is_valid, -self.ev.objective) >= (ev.is_valid, -ev.objective):
            return False
        self.ev, self.routes, self.source = ev, routes, source
        return True


def _rank(ci: CompiledInstance, routes) -> tuple[bool, float]:
    ev = evaluate(ci, routes)
    return (not ev.is_valid, ev.objective)


def _import_cp_model() -> None:
    try:
        import ortools.sat.python.cp_model  # noqa: F401
    except Exception:  # reported when CP-SAT is first used
        logger.exception("hybrid: importing OR-Tools failed")


def _local_search():
    """``solvers.local_search.improve`` or None when that module is not there."""
    if importlib.util.find_spec("solvers.local_search") is None:
        return None
    from solvers.local_search import improve

    return improve


class HybridSolver:
    """Rule, policy proposals, QP repair, local search and CP-SAT; see the module docstring.

    Parameters
    ----------
    checkpoint
        Path stem of the policy checkpoint (default the shipped ``rl/models/default``).
    samples
        Sampled rollouts besides the greedy one (``K``).
    neighbourhood
        Initial number of AGVs in an LNS neighbourhood.
    free_tasks
        Initial number of tasks an LNS move frees (grows up to :data:`MAX_FREE_TASKS`).
    strategies
        LNS neighbourhood strategies taken in turn (a subset of :data:`STRATEGIES`).
    policy, qp, ls, mip
        The switches of the pipeline (default: the class attributes, all on for ``hybrid``).
    """

    name = "hybrid"
    use_policy = True
    use_qp = True
    use_ls = True
    use_mip = True

    def __init__(self, checkpoint: str | Path | None = None, samples: int = 32, neighbourhood: int = 2,
                 free_tasks: int = 8, strategies: tuple[str, ...] = STRATEGIES, *, policy: bool | None = None,
                 qp: bool | None = None, ls: bool | None = None, mip: bool | None = None) -> None:
        if samples < 0:
            raise ValueError(f"samples: must be >= 0, got {samples}")
        if neighbourhood < 1:
            raise ValueError(f"neighbourhood: must be >= 1, got {neighbourhood}")
        if not 1 <= free_tasks <= MAX_FREE_TASKS:
            raise ValueError(f"free_tasks: must be in [1, {MAX_FREE_TASKS}], got {free_tasks}")
        strategies = tuple(strategies)
        if not strategies or any(s not in STRATEGIES for s in strategies):
            raise ValueError(f"strategies: must be a non-empty subset of {STRATEGIES}, got {strategies}")
        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.samples = int(samples)
        self.neighbourhood = int(neighbourhood)
        self.free_tasks = int(free_tasks)
        self.strategies = strategies
        for flag, value in (("use_policy", policy), ("use_qp", qp), ("use_ls", ls), ("use_mip", mip)):
            if value is not None:
                setattr(self, flag, bool(value))
        self._policy = None  # (kind, agent, env_config, meta) once loaded
        self._load_error: str | None = None

    # ------------------------------------------------------------ the policy
    def load(self, allow_torch: bool = True) -> None:
        """Load the policy now (numpy when :mod:`rl.np_policy` is there, else torch).

        Raises
        ------
        Exception
            Whatever loading the checkpoint raised.
        """
        if self._policy is not None:
            return
        meta = None
        meta_path = self.checkpoint.with_suffix(".json")
        if meta_path.is_file():
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if importlib.util.find_spec("rl.np_policy") is not None:
            from rl.np_policy import load_policy

            agent, cfg = load_policy(self.checkpoint)
            self._policy = ("numpy", agent, cfg, meta)
            return
        if not allow_torch:
            raise RuntimeError("no numpy policy and no time to import torch")
        import torch

        from rl.agent_io import load_agent

        torch.set_num_threads(1)  # CP-SAT and local search share the 2-core machine
        agent, args = load_agent(self.checkpoint)
        self._policy = ("torch", agent, args.env_config(), meta)

    def _proposals(self, ci, budget: Budget, seed: int, best: _Best, stats: dict, t0: float):
        """Rollouts of the policy offered to ``best``; returns ``(pref, order key, meta)`` or Nones."""
        n = ci.num_tasks
        estimate = GREEDY_S_BASE + GREEDY_S_PER_TASK2 * n * n
        share = 1.0 if not (self.use_qp or self.use_ls or self.use_mip) else POLICY_SHARE  # policy only: all
        load_s = 0.0 if self._policy is not None else POLICY_LOAD_S
        if estimate + load_s > share * (budget.remaining() - RESERVE_S):
            stats["rl"] = {"skipped": "loading the policy and its greedy rollout would not fit in its share of the time",
                           "greedy_estimate_s": round(estimate, 4)}
            return None, None, None
        try:
            torch_ok = budget.remaining() >= MIN_TORCH_BUDGET_S or "torch" in sys.modules
            self.load(allow_torch=torch_ok)
        except Exception as exc:  # the pipeline goes on without the policy
            msg = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            stats["errors"].append(f"model load: {msg}")
            stats["rl"] = {"loaded": False}
            return None, None, None
        kind, agent, cfg, meta = self._policy
        from rl.decode import decode

        stats["rl"] = rl = {"policy": kind, "model_ready_s": round(time.perf_counter() - t0, 4)}
        start = time.monotonic()
        left = max(0.0, budget.remaining() - RESERVE_S)
        deadline = start + min(left, max(share * left, 1.5 * estimate))
        rl["greedy_estimate_s"] = round(estimate, 4)
        runs = decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=deadline)
        greedy_s = time.monotonic() - start
        # The K samples run as one batch (rollouts unfinished at the deadline are lost), so K shrinks
        # to what the time left affords.
        k = min(self.samples, int(samples_per_greedy(n) * (deadline - time.monotonic()) / max(greedy_s, 1e-3)))
        rl["samples"] = max(0, k)
        if k >= 2:
            # One instance copy per sample, so each Decoded holds one sampled rollout (one batch).
            runs += decode(agent, [ci] * k, cfg, greedy=False, samples=1, seed=seed, deadline=deadline)
        done = [d for d in runs if d.routes is not None]
        rl.update(rollouts=len(runs), finished=len(done), greedy_objective=runs[0].greedy_objective,
                  greedy_s=round(greedy_s, 4), decode_end_s=round(time.perf_counter() - t0, 4))
        if not done:
            return None, None, meta
        n, m = ci.num_tasks, ci.num_agvs
        freq = np.zeros((n, m))
        for d in done:
            for a, r in enumerate(d.routes):
                freq[list(r), a] += 1.0
            best.offer(ci, d.routes, "rl")
        top = min(done, key=lambda d: d.objective)
        rl["best_objective"] = top.objective
        key = np.asarray(evaluate(ci, top.routes).completion, dtype=float)
        greedy = next((d.routes for d in runs[:1] if d.routes is not None), None)
        return freq / len(done), (top.routes, key, greedy), meta

    # ---------------------------------------------------------------- solve
    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        from solvers.rule import dispatch_shortest_first

        best = _Best()
        best.offer(ci, dispatch_shortest_first(ci), "rule")
        stats: dict = {"rule_objective": best.ev.objective, "checkpoint": str(self.checkpoint), "errors": [],
                       "switches": {"policy": self.use_policy, "qp": self.use_qp, "ls": self.use_ls,
                                    "mip": self.use_mip},
                       "lns": {s: {"tries": 0, "accepted": 0, "gain": 0.0} for s in self.strategies},
                       "stop_reason": "time_limit", "timeline": []}
        proof: tuple[str, float | None] = ("", None)
        try:
            proof = self._search(ci, budget, seed, best, stats, t0)
        except Exception as exc:  # anytime: keep the incumbent, say what failed
            logger.exception("%s on %s failed; returning the best schedule so far (%s)", self.name,
                             ci.instance.name, best.source)
            stats["errors"].append("".join(traceback.format_exception_only(type(exc), exc)).strip())
        stats["best_source"] = best.source
        status, bound = proof
        if status == "infeasible" and not best.ev.is_valid:
            return build_solution(ci, self.name, None, "infeasible", runtime_s=time.perf_counter() - t0,
                                  seed=seed, stats=stats)
        if status != "optimal" or bound is None:
            status, bound = ("feasible" if best.ev.is_valid else "unknown"), None
        return build_solution(ci, self.name, best.routes, status, bound=bound, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)

    def _search(self, ci, budget: Budget, seed: int, best: _Best, stats: dict, t0: float):
        rng = np.random.default_rng(seed)
        n = ci.num_tasks
        self._importer = None
        self._elite = None
        if (self.use_mip and not (self.use_ls and n > LNS_MAX_TASKS)
                and "ortools.sat.python.cp_model" not in sys.modules
                and budget.remaining() > BACKGROUND_IMPORT_MIN_S):
            # OR-Tools takes 0.5-1.2 s to import on the loaded 2-core machine: import it beside the
            # policy and local search (measured: the main thread keeps ~85 % of its speed). Not a
            # daemon (an interpreter exiting mid-import can abort), so only with ample time left.
            self._importer = threading.Thread(target=_import_cp_model, name="hybrid-ortools-import")
            self._importer.start()
        timeline = stats["timeline"]

        def mark(stage: str) -> None:
            # (stage, seconds since the start, incumbent objective) when the incumbent changed (the
            # bench keeps a cell's stats only while their JSON is short)
            if not timeline or best.ev.objective < timeline[-1][2] or len(timeline) < 3:
                if len(timeline) >= TIMELINE_MAX:
                    del timeline[1]
                timeline.append((stage, round(time.perf_counter() - t0, 4), float(best.ev.objective)))

        mark("rule")
        rule_routes = best.routes
        pref = order = meta = None
        if self.use_policy and n:
            pref, order, meta = self._proposals(ci, budget, seed, best, stats, t0)
            mark("policy")
        candidates = [best.routes] + ([order[2]] if order is not None and order[2] is not None else [])
        if self.use_qp and pref is not None and budget.remaining() > RESERVE_S:
            qp_routes = self._qp(ci, pref, order, meta, stats, QP_SHARE * (budget.remaining() - RESERVE_S))
        else:
            qp_routes = None
        if qp_routes is not None:
            best.offer(ci, qp_routes, "qp")
            candidates.append(qp_routes)
            mark("qp")
        improve = _local_search() if self.use_ls else None
        if self.use_ls and improve is None:
            stats["errors"].append("local search: solvers.local_search is not available")
        if improve is not None:
            # a portfolio: a short slice from each distinct start (the best rollout, the greedy one,
            # the QP plan, the rule), as local search's outcome varies more with its start and its
            # random moves than the starts' objectives do; the best result goes on
            starts = list(dict.fromkeys(tuple(tuple(int(j) for j in r) for r in c) for c in candidates + [rule_routes]))
            total = PORTFOLIO_SHARE * max(0.0, budget.remaining() - RESERVE_S)
            # each slice at least PORTFOLIO_MIN_S (shorter ones gain less than one longer run): the
            # best starts first
            keep = max(1, min(len(starts), int(total / PORTFOLIO_MIN_S)))
            starts = sorted(starts, key=lambda r: (not evaluate(ci, r).is_valid, evaluate(ci, r).objective))[:keep]
            stats["portfolio_starts"] = len(starts)
            per = total / len(starts)
            results = []
            for routes in starts:
                left = budget.remaining() - RESERVE_S
                if left <= 0:
                    break
                out = self._ls(ci, improve, routes, budget, rng, best, stats, min(1.0, per / left))
                if out is not None:
                    results.append(tuple(tuple(int(j) for j in r) for r in out))
            # the runner-up of the portfolio stays an elite start: later local-search turns alternate
            # between the incumbent and it (a start that converges slower can end in a better basin)
            others = sorted((r for r in set(results) if r != best.routes), key=lambda r: _rank(ci, r))
            self._elite = others[0] if others else None
            mark("ls")
        if not self.use_mip:
            if improve is not None:
                self._ls(ci, improve, best.routes, budget, rng, best, stats, 1.0)
                mark("ls")
            return ("", None)
        whole = n <= FULL_MAX_TASKS or ci.num_agvs <= 1
        if n > LNS_MAX_TASKS and improve is not None:
            # measured (bench medium-large, 10 s): on 1000 tasks local search alone ended 4-6x lower
            # than with LNS turns, which cut its runs short; CP-SAT moves of <= 12 tasks barely move
            # such a plan
            stats["mip"] = f"LNS off above {LNS_MAX_TASKS} tasks: local search takes the time"
            self._ls(ci, improve, best.routes, budget, rng, best, stats, 1.0)
            mark("ls")
            return ("", None)
        if not self._ortools_ready(budget, stats):
            if improve is not None:
                self._ls(ci, improve, best.routes, budget, rng, best, stats, 1.0)
                mark("ls")
            return ("", None)
        if whole:
            proof = self._full(ci, budget, seed, best, stats, mark)
            if not proof[0] and improve is not None and budget.remaining() > RESERVE_S + MIN_SUBSOLVE_S:
                self._ls(ci, improve, best.routes, budget, rng, best, stats, 1.0)
                mark("ls")
            return proof
        return self._lns(ci, budget, seed, best, stats, pref, rng, improve, mark)

    def _ortools_ready(self, budget: Budget, stats: dict) -> bool:
        """Import OR-Tools' CP-SAT when there is time for it and a solve after it (timed in stats)."""
        importer = getattr(self, "_importer", None)
        if importer is not None:
            start = time.monotonic()
            importer.join(timeout=max(0.0, budget.remaining() - RESERVE_S))
            stats["ortools_import_wait_s"] = round(time.monotonic() - start, 4)
            if importer.is_alive():
                stats["mip"] = "not started: OR-Tools was still importing"
                return False
        if "ortools.sat.python.cp_model" not in sys.modules:
            if budget.remaining() < MIN_MIP_S + RESERVE_S:
                stats["mip"] = f"not started: less than {MIN_MIP_S:g} s left before importing OR-Tools"
                return False
            start = time.monotonic()
            import ortools.sat.python.cp_model  # noqa: F401  (0.5 s, more on a loaded machine)

            stats["ortools_import_s"] = round(time.monotonic() - start, 4)
        if budget.remaining() < RESERVE_S + 2 * MIN_SUBSOLVE_S:
            stats["mip"] = "not started: no time left after importing OR-Tools"
            return False
        return True

    def _qp(self, ci, pref, order, meta, stats: dict, time_s: float):
        from rl.repair_qp import SLACK_PRICE, repair_allocation, routes_from_allocation

        if ci.num_tasks * ci.num_agvs > QP_MAX_VARS:
            stats["qp"] = {"status": f"not run: more than {QP_MAX_VARS} allocation variables"}
            return None
        w_bal, w_due = multiplier_weights(meta)
        qp = repair_allocation(ci, pref, slack_prices=(SLACK_PRICE * w_bal, SLACK_PRICE * w_due),
                               time_limit_s=max(0.01, time_s))
        qp_routes = routes_from_allocation(qp.allocation, order[1], ci.num_agvs)
        stats["qp"] = {"status": qp.status, "objective": evaluate(ci, qp_routes).objective,
                       "slack_weights": [w_bal, w_due],
                       "balance_slack": float(qp.balance_slack.sum()), "due_slack": float(qp.due_slack.sum()),
                       "changed_tasks": int(np.sum(qp.allocation != pref.argmax(axis=1)))}
        return qp_routes

    def _ls(self, ci, improve, routes, budget: Budget, rng, best: _Best, stats: dict, share: float):
        """One local-search slice from ``routes`` (``share`` of the time left), offered to ``best``; its plan."""
        left = budget.remaining() - RESERVE_S
        if left <= 0:
            return None
        rec = stats.setdefault("ls", {"slices": 0, "accepted": 0, "seconds": 0.0})
        start = time.monotonic()
        out = improve(ci, routes, start + share * left, rng)
        rec["slices"] += 1
        rec["seconds"] = round(rec["seconds"] + time.monotonic() - start, 4)
        if best.offer(ci, out, "ls"):
            rec["accepted"] += 1
        return out

    def _cpsat(self, sub, budget: Budget, time_s: float, seed: int, hint):
        from solvers.cpsat import CpSatSolver

        sub_budget = Budget(time_limit_s=time_s, deadline=time.monotonic() + time_s, workers=budget.workers,
                            deterministic=budget.deterministic)
        return CpSatSolver().solve(sub, sub_budget, seed=seed, hint_routes=hint)

    def _full(self, ci, budget: Budget, seed: int, best: _Best, stats: dict, mark):
        """One CP-SAT solve of the whole instance, hinted with the incumbent; its proof if any."""
        left = budget.remaining() - RESERVE_S - CPSAT_MARGIN_S
        # local search goes on after an unproven solve (when CP-SAT proves, it proves fast)
        time_s = left if not self.use_ls else max(min(left, 3 * MIN_SUBSOLVE_S), FULL_SHARE * left)
        if time_s < MIN_SUBSOLVE_S:
            return ("", None)
        sol = self._cpsat(ci, budget, time_s, seed, best.routes)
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

    # ------------------------------------------------------------------ LNS
    def _lns(self, ci, budget: Budget, seed: int, best: _Best, stats: dict, pref, rng, improve, mark):
        m = ci.num_agvs
        size, free = min(self.neighbourhood, m), self.free_tasks
        tried: set = set()
        fails = skips = turn = tries = ls_turns = 0
        slice_s = max(MIN_SUBSOLVE_S, min(MAX_SUBSOLVE_S, 0.1 * budget.time_limit_s))
        # local search and CP-SAT take turns: a burst of LNS moves, then a local-search slice
        # LS_LNS_RATIO times as long (measured: local search gains more per second on 50-1000 tasks)
        lns_burst = max(2 * MIN_SUBSOLVE_S, LNS_BURST_SHARE * budget.time_limit_s)
        burst_start = time.monotonic()
        while budget.remaining() > RESERVE_S + MIN_SUBSOLVE_S:
            if improve is not None and time.monotonic() - burst_start >= lns_burst:
                left = budget.remaining() - RESERVE_S
                elite = getattr(self, "_elite", None)
                ls_turns += 1
                from_elite = elite is not None and ls_turns % 2 == 0
                before = best.routes
                out = self._ls(ci, improve, elite if from_elite else best.routes, budget, rng, best, stats,
                               min(1.0, LS_LNS_RATIO * lns_burst / left))
                if out is not None:
                    out = tuple(tuple(int(j) for j in r) for r in out)
                    if best.routes != before:  # a new incumbent: the old one becomes the elite
                        self._elite = before if from_elite else elite
                    elif from_elite:
                        self._elite = out
                mark("ls")
                burst_start = time.monotonic()
                continue
            if budget.iterations is not None and tries >= budget.iterations:
                stats["stop_reason"] = "iterations"
                break
            if skips > 8 * len(self.strategies):
                if size >= m and free >= MAX_FREE_TASKS:
                    stats["stop_reason"] = "exhausted"
                    break
                size, free, skips = min(m, size + 1), min(MAX_FREE_TASKS, free + 2), 0
            strategy = self.strategies[turn % len(self.strategies)]
            turn += 1
            agvs, keep = self._pick(strategy, ci, best, pref, size, free, rng)
            key = (tuple(agvs), tuple(keep[a] for a in agvs), tuple(best.routes[a] for a in agvs))
            if key in tried or not any(len(best.routes[a]) > keep[a] for a in agvs):
                skips += 1
                continue
            tried.add(key)
            skips = 0
            tries += 1
            gain = self._lns_move(ci, agvs, keep, best, min(slice_s, budget.remaining() - RESERVE_S), budget,
                                  seed + turn, strategy)
            rec = stats["lns"][strategy]
            rec["tries"] += 1
            if gain > 0:
                rec["accepted"] += 1
                rec["gain"] += gain
                fails = 0
                mark(f"lns:{strategy}")
            else:
                fails += 1
                if fails >= 2 * len(self.strategies):
                    size, free, fails = min(m, size + 1), min(MAX_FREE_TASKS, free + 2), 0
        stats["lns_final"] = {"agvs": size, "free_tasks": free, "tries": tries}
        mark("lns")
        return ("", None)

    def _pick(self, strategy: str, ci, best: _Best, pref, size: int, free: int, rng):
        """AGVs of a neighbourhood and, per AGV, how many of its first tasks stay fixed."""
        m, n = ci.num_agvs, ci.num_tasks
        routes = best.routes
        agv_of = np.full(n, -1)
        pos = np.zeros(n, dtype=int)
        for a, r in enumerate(routes):
            agv_of[list(r)] = a
            pos[list(r)] = np.arange(len(r))
        served = np.flatnonzero(agv_of >= 0)
        chosen: list[int] = []
        seed_task = None
        if strategy == "confidence" and pref is not None and served.size:
            conf = pref[served, agv_of[served]] + 1e-6 * rng.random(served.size)
            seed_task = int(served[np.argmin(conf)]) if rng.random() < 0.5 else \
                int(served[rng.choice(np.argsort(conf)[:max(1, served.size // 5)])])
            chosen.append(int(agv_of[seed_task]))
            chosen.extend(int(b) for b in np.argsort(-pref[seed_task], kind="stable") if int(b) != chosen[0])
            chosen = chosen[:size]
        elif strategy == "latest":
            finish = np.asarray(best.ev.agv_finish, dtype=float)
            chosen = [int(np.argmax(finish))]
            low = int(np.argmin(finish))
            if low != chosen[0] and size > 1:
                chosen.append(low)
        elif served.size:
            seed_task = int(rng.choice(served))
            chosen.append(int(agv_of[seed_task]))
        rest = [a for a in rng.permutation(m).tolist() if a not in chosen]
        chosen = sorted(chosen + rest[:size - len(chosen)])
        per = max(1, free // len(chosen))
        keep = {}
        t_cut = None if seed_task is None else float(best.ev.pickup_start[seed_task])
        for a in chosen:
            r = routes[a]
            if seed_task is not None and a == agv_of[seed_task]:
                k = int(pos[seed_task])
            elif t_cut is not None:
                starts = np.asarray([best.ev.pickup_start[j] for j in r], dtype=float)
                k = int(np.searchsorted(starts, t_cut))
            else:
                k = 0
            keep[a] = max(k, len(r) - per)
        return chosen, keep

    def _lns_move(self, ci, agvs: list[int], keep: dict, best: _Best, time_s: float, budget: Budget, seed: int,
                  strategy: str) -> float:
        """Re-solve the freed suffixes of ``agvs`` (hinted with the current ones); the gain if accepted."""
        tasks = sorted(j for a in agvs for j in best.routes[a][keep[a]:])
        if not tasks or time_s <= 0:
            return 0.0
        starts = None
        if any(keep.values()):
            prefix_ev = evaluate(ci, [best.routes[a][:keep.get(a, 0)] for a in range(ci.num_agvs)])
            back = ci.instance.constraints.return_to_start
            starts = []
            for a in agvs:
                if not keep[a]:
                    starts.append(None)
                    continue
                last = best.routes[a][keep[a] - 1]
                end = int(ci.delivery[last])
                used = float(prefix_ev.agv_distance[a]) - (float(ci.dist[end, ci.agv_start[a]]) if back else 0.0)
                starts.append((end, float(prefix_ev.completion[last]), used))
        sub = sub_instance(ci, agvs, tasks, starts)
        index = {j: k for k, j in enumerate(tasks)}
        hint = [tuple(index[j] for j in best.routes[a][keep[a]:]) for a in agvs]
        sol = self._cpsat(sub, budget, time_s, seed, hint)
        if sol.routes is None:
            return 0.0
        routes = list(best.routes)
        for i, a in enumerate(agvs):
            routes[a] = tuple(best.routes[a][:keep[a]]) + tuple(tasks[k] for k in sol.routes[i])
        before = best.ev.objective
        if best.offer(ci, routes, f"lns:{strategy}"):
            return max(before - best.ev.objective, 1e-12)  # an invalid plan made valid may cost objective
        return 0.0


class HybridRlSolver(HybridSolver):
    """Ablation: the policy's proposals only (best of greedy + K samples)."""

    name = "hybrid-rl"
    use_qp = use_ls = use_mip = False


class HybridRlQpSolver(HybridSolver):
    """Ablation: the policy's proposals and the QP repair."""

    name = "hybrid-rl-qp"
    use_ls = use_mip = False


class HybridRlMipSolver(HybridSolver):
    """Ablation: the policy's proposals and CP-SAT (no QP, no local search)."""

    name = "hybrid-rl-mip"
    use_qp = use_ls = False


class HybridNoLsSolver(HybridSolver):
    """Ablation: policy, QP and CP-SAT, without local search."""

    name = "hybrid-nols"
    use_ls = False


class HybridNoMipSolver(HybridSolver):
    """Ablation: policy, QP and local search, without CP-SAT."""

    name = "hybrid-nomip"
    use_mip = False
