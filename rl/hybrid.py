"""The ``hybrid`` solver: policy proposals, QP repair, local search and CP-SAT neighbourhood search.

An anytime pipeline, all of it within ``budget.remaining()`` (a valid schedule
exists from the first milliseconds; every later stage only replaces the
incumbent by a plan the evaluator scores better, valid before invalid):

1. **Rule.** The shortest-distance-first schedule is the first incumbent, and
   what is returned if anything later fails (the exception is logged and
   recorded in ``stats["errors"]``; the best incumbent so far is kept).
2. **Proposals** (switch ``policy``: off in ``hybrid``, whose held-out ablation did not show a significant gain; in
   ``hybrid-policy`` at time limits of at most :data:`POLICY_MAX_S_PER_TASK` seconds per task; not on instances that
   CP-SAT solves whole, :meth:`solvers.portfolio.SearchPortfolio.whole`: there the hint comes from local search and
   the time goes to the proof). The IPPO policy, in numpy (:func:`rl.np_policy.load_policy`, no torch import) when
   that module is there, else the torch agent (only with :data:`MIN_TORCH_BUDGET_S` seconds left: importing torch
   costs 2-6 s), decodes its greedy rollout (:func:`rl.decode.decode`, through :mod:`rl.fast_decode`) when loading
   it (:data:`POLICY_LOAD_S`) plus the estimated rollout (:data:`GREEDY_S_BASE` + :data:`GREEDY_S_PER_TASK2`
   ``n^2``) fit in :data:`POLICY_MAX_SHARE` of the time left (the estimate is scaled by how much slower than
   :data:`POLICY_LOAD_S` the loading was). Then, within :data:`POLICY_SHARE` of the time (none when search follows;
   the whole budget in the policy-only variants), one POMO batch (multi-start x augmentations) and ``samples``
   sampled rollouts. The per-task AGV preferences ``P[j, a]`` are the frequencies with which task ``j`` went to AGV
   ``a`` across the finished rollouts. Every rollout is a candidate start of the search.
3. **QP repair** (switch ``qp``, off in ``hybrid``: in the ablation it never
   improved on the best rollout, ``docs/results.md``; on in ``hybrid-qp``;
   :mod:`rl.repair_qp`, OSQP). ``P`` projected
   onto the continuous relaxation with work prices, zeta-balance and
   due-capacity rows, rounded by argmax, sequenced in the order of the best
   rollout; a candidate. The slack prices of the balance and due rows are
   weighted by the checkpoint's augmented-Lagrangian multipliers when its
   JSON has them (:func:`multiplier_weights`; see there for the shipped
   model).
3b. **Routing** (switch ``routing``; on instances of :data:`ROUTING_MIN_TASKS` tasks and more with
   :data:`ROUTING_MIN_S` seconds left, conflicts ``off``): :class:`solvers.routing.RoutingSolver` (one node
   per task, cheapest insertion, guided local search re-scored by the evaluator) on at least
   :data:`ROUTING_SHARE` of the time left, more when its insertion needs it, never more than
   :data:`ROUTING_MAX_SHARE`; its plan is a candidate start of the search. Up to
   ``ls_first_max_tasks`` (100) tasks the order is the other way round: local search first (the ``ls`` solver's
   start and stream, :data:`LS_FIRST_SHARE` of the time), guided local search from its plan
   (:data:`ROUTING_AFTER_LS_SHARE` of what is left), local search again. ``hybrid-norouting``,
   ``hybrid-lsfirst`` (that order at every size) and ``hybrid-insertfirst`` (insertion first at every size) are
   the ablations.
4. **Search** (:class:`solvers.portfolio.SearchPortfolio`, which needs no
   policy): switch ``ls``, a local-search portfolio from the best distinct
   starts, the rule plan always among them with the ``ls`` solver's random
   stream (so the search ``ls`` makes is one arm), then local search from the
   incumbent; switch ``mip``, CP-SAT on the whole instance (at most
   :data:`solvers.portfolio.FULL_MAX_TASKS` tasks; its proof gives
   ``optimal``; there one local search, the ``ls`` solver's own, runs through the whole budget, and CP-SAT in a
   pause of it, :meth:`solvers.portfolio.SearchPortfolio._whole_together`; ``hybrid-beside``: CP-SAT beside it on
   another core; ``hybrid-serial``: a slice, CP-SAT, then a new search) or, at time limits of
   :data:`solvers.portfolio.LNS_MIN_LIMIT_S` seconds and more, large-neighbourhood search over route suffixes
   (:mod:`solvers.lns`), whose ``confidence`` strategy frees the tasks
   whose AGV the policy's ``P`` was least sure of. Local search is a switch
   of its own, not part of "MIP repair", so that the ablation separates what
   CP-SAT adds from what cheap moves add. See :mod:`solvers.portfolio` for
   the shares of time, the LNS strategies and turns and the OR-Tools import
   (started in the background before the policy stage).

Status through :func:`hybrid_sched.solution.build_solution` (given
:data:`~hybrid_sched.solution.NO_PROOF` without a proof): ``feasible`` when the
evaluator finds the plan valid, else ``unknown``; ``optimal`` (with
CP-SAT's bound) only as said above; ``infeasible`` only when CP-SAT proved
the *full* instance infeasible. ``stats["stop_reason"]`` is ``optimal``,
``infeasible``, ``iterations`` (``budget.iterations`` LNS moves),
``exhausted`` or ``time_limit``. Every stage ranks plans by
:func:`hybrid_sched.evaluator.plan_key` (violations, then the evaluator's
objective: what the benchmark measures).

Variants (registry names): ``hybrid`` (routing stage, local search, CP-SAT; no policy), ``hybrid-policy`` (the
policy's greedy start at short limits per task), ``hybrid-nopolicy`` (``hybrid``'s name in the ablation runs),
``hybrid-norouting``, ``hybrid-serial`` (small instances: local search, CP-SAT, local search anew),
``hybrid-beside`` (small instances: CP-SAT beside the local search),
``hybrid-qp`` (policy and QP),
``hybrid-nomip`` (policy + local search),
``hybrid-rl`` (policy only: best of greedy + K samples), ``hybrid-rl-qp``,
``hybrid-rl-mip`` (policy + CP-SAT, no local search) and ``hybrid-nols``
(policy + QP + CP-SAT).
"""


from __future__ import annotations

import importlib.util
import json
import logging
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from hybrid_sched._platform import process_age_s
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.solution import NO_PROOF, Solution, build_solution
from solvers.base import Budget
from solvers.incumbent import Incumbent
from solvers.lns import MAX_FREE_TASKS, STRATEGIES  # noqa: F401  (re-exported: the constructor's limits)
from solvers.portfolio import FULL_MAX_TASKS, LNS_MIN_LIMIT_S, RESERVE_S, SearchPortfolio, Timeline

logger = logging.getLogger(__name__)

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "default"
MIN_TORCH_BUDGET_S = 6.0
"""Without the numpy policy, the torch policy is loaded only with at least this many seconds left."""
POLICY_SHARE = 0.0
"""Share of the time left by which the policy stage's batches (multi-start, samples) end when search follows:
none, the greedy rollout alone is the start. On tuning t50 and t200 at 1 s and 10 s (benchmarks/policy-fast) the
greedy rollout alone beat a POMO batch on 15 % of the time (the rl solver's 20 starts x up to 8 augmentations, then
samples) at both limits: the batch's best rollout was rarely a better start, and local search lost its time. The
policy-only variants (``hybrid-rl``...) use the whole budget for batches. (0.35, then 0.15 of the time with the
environment loop's rollouts: benchmarks/hybrid-ablation.)"""
POLICY_MAX_S_PER_TASK = 0.1
"""``hybrid-policy`` takes the policy's greedy rollout as a start only when the time limit per task is at most this many
seconds: there local search from the rule plan has not converged, and the greedy rollout is the better start
(tuning t200 at 1 s, 0.005 s per task: 6 wins / 2 losses against no policy, geometric mean 0.573; tuning t50 at 1 s,
0.02 s: 6 / 2, 0.923; t200 at 10 s, 0.05 s: 5 / 3, 0.996), not where it has (t50 at 10 s, 0.2 s per task: 3 / 1 / 4,
1.019; benchmarks/policy-fast). On the held-out suites the gain was not significant (benchmarks/heldout-final2),
so ``hybrid`` takes none."""
POLICY_MAX_SHARE = 0.35
"""Loading the policy and its greedy rollout may take up to this share of the time left (past
:data:`POLICY_SHARE`): on 200 tasks at a 1 s limit they take about a quarter of what is left, and the greedy
rollout is the start that local search from the rule plan does not reach in that time (held-out t200, ``rl`` at
1 s beat ``hybrid`` on 3 of 8, benchmarks/heldout-final)."""
POLICY_LOAD_S = 0.15
"""Estimated seconds to import the numpy policy and read the checkpoint when ``hybrid_sched`` and local search
are already imported (measured 0.10-0.13 s on the quiet machine, 2026-12-17: ``rl.np_policy`` 0.10 s, of which
gymnasium 0.06 s, the weights 0.03 s)."""
GREEDY_S_BASE, GREEDY_S_PER_TASK2 = 0.01, 1.5e-6
"""Estimated seconds of one greedy rollout of the numpy policy through :mod:`rl.fast_decode`: ``base + c n^2``
(measured quiet: 0.014-0.019 s at 50 tasks, 0.048-0.096 s at 200, 0.87 s wall at 1000 x 50,
benchmarks/rl-inference; the environment loop, which a model with feasibility masks still takes, is about 3x
slower: the greedy rollout may take :data:`GREEDY_SLACK` times the estimate)."""
GREEDY_SLACK = 3.0
"""The greedy rollout may take up to this many times its (load-scaled) estimate, past the stage's share."""
MULTI_ROW_COST = 0.5
"""Estimated cost of one multi-start row as a share of the greedy rollout's (measured with the fast decoder,
quiet: 0.40-0.45 at 200 tasks x 20 AGVs, 0.1-0.3 at 50 tasks: a batch cut by its deadline yields nothing, so
the larger)."""
MULTI_STARTS, MULTI_AUGMENTS = 20, 8
"""Most multi-start first decisions and augmentations of the stage's batch (the ``rl`` solver's defaults);
augmentations shrink first, then starts, to what :data:`POLICY_SHARE` affords."""
QP_SHARE = 0.1
"""Share of the time left that OSQP may take (its ``time_limit``; setup comes on top)."""
LS_FIRST_SHARE = 0.4
"""Routing after local search (instances of at most ``ls_first_max_tasks`` tasks): share of the time left that local
search takes before the routing stage. Tuning t50 at 10 s, two runs (benchmarks/hybrid-lsfirst): 0.4 with
ROUTING_AFTER_LS_SHARE 0.5 against the insertion-first hybrid 10 wins, 1 tie, 5 losses, against ls 12 / 1 / 3
(0.25, 0.55, or 0.3 for the routing share: one run each, no better); on tuning t200 it lost to insertion first at
10 s (1 / 3, 1.74x) and at 60 s (1 / 3, 1.28x): there the insertion's start is what local search cannot reach."""
ROUTING_AFTER_LS_SHARE = 0.5
"""``routing_after_ls``: share of the time left after that first local search that guided local search takes."""
ROUTING_MIN_TASKS = 30
"""The routing stage (``use_routing``) runs on instances of at least this many tasks (below, local search and
CP-SAT's whole-instance solve have the time to themselves)."""
ROUTING_MIN_S = 4.0
"""... and only with at least this many seconds left: OR-Tools' cheapest insertion alone takes seconds on
200 tasks, and the routing solver falls back to the rule plan when it does not fit."""
ROUTING_SHARE = 0.5
"""The share of the time left that the routing stage uses at least; the portfolio's local search continues from
the best of its plan and the others."""
ROUTING_SLACK_S = 1.0
"""Seconds past the insertion's estimate that the stage keeps for building the model and guided local search."""
ROUTING_MAX_SHARE = 0.8
"""The stage takes more than :data:`ROUTING_SHARE` when OR-Tools' cheapest insertion needs it (its estimated
time, :func:`solvers.routing.insertion_seconds`), up to this share; it is skipped when even that is too little
(from the rule plan, guided local search gained little over local search on 200 tasks: tuning t200 at 10 s,
1.8x worse on one file with half the time)."""
QP_MAX_VARS = 20000
"""The QP is not built above this many allocation variables ``n x m`` (setup alone takes seconds)."""


def samples_per_greedy(n: int) -> float:
    """Sampled rollouts (one batch) costing about one greedy rollout's time on ``n`` tasks.

    Measured with the numpy policy on the loaded 2-core machine: 8 samples in 1.4x the greedy time
    at 12 tasks, 2.9x at 50, 5x at 200 (the batch amortises the per-step overhead less as the
    attention grows); ``max(1, 6 / (1 + n / 25))`` stays below those ratios, so the batch fits.
    """
    return max(1.0, 6.0 / (1.0 + n / 25.0))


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


class HybridSolver:
    """Rule plan, OR-Tools routing stage, then local search and CP-SAT (:class:`solvers.portfolio.SearchPortfolio`).

    See the module docstring.

    Parameters
    ----------
    checkpoint
        Path stem of the policy checkpoint (default the shipped ``rl/models/default``).
    samples
        Sampled rollouts besides the greedy one (``K``).
    neighbourhood, free_tasks, strategies
        The LNS settings of :class:`solvers.portfolio.SearchPortfolio`.
    policy, qp, ls, mip
        The switches of the pipeline (default: the class attributes; ``hybrid``: all but ``qp``).
    """

    name = "hybrid"
    # the policy's greedy start (hybrid-policy): on the held-out suites removing it did not cost significantly
    # (benchmarks/heldout-final2: p = 0.44-1), so by issue 10's rule it is not in the default
    use_policy = False
    policy_max_s_per_task = POLICY_MAX_S_PER_TASK
    use_qp = False  # no gain in the ablation (docs/results.md); the variant hybrid-qp has it
    use_routing = True  # tuning t50/t200 at 10 s: better than without on 9 of 12 (benchmarks/hybrid-routing)
    ls_first_max_tasks = 100  # up to this many tasks: local search, routing from its plan, local search again
    use_ls = True
    use_mip = True
    whole_together: bool | str = True  # small instances: one local search, CP-SAT in a pause of it (hybrid-serial: not)
    whole_turn = "stall"  # ... once the search has converged (hybrid-fixedturn: after a fixed share of the time)

    def __init__(self, checkpoint: str | Path | None = None, samples: int = 32, neighbourhood: int = 2,
                 free_tasks: int = 8, strategies: tuple[str, ...] = STRATEGIES, *, policy: bool | None = None,
                 qp: bool | None = None, ls: bool | None = None, mip: bool | None = None,
                 model_dir: str | Path | None = None) -> None:
        if samples < 0:
            raise ValueError(f"samples: must be >= 0, got {samples}")
        if model_dir is not None:  # solve --model DIR: a hybrid-sched train run folder or a checkpoint stem
            from rl.checkpoint import resolve_model

            checkpoint = resolve_model(model_dir)
        SearchPortfolio(neighbourhood=neighbourhood, free_tasks=free_tasks, strategies=strategies)  # checks them
        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.samples = int(samples)
        self.neighbourhood = int(neighbourhood)
        self.free_tasks = int(free_tasks)
        self.strategies = tuple(strategies)
        for flag, value in (("use_policy", policy), ("use_qp", qp), ("use_ls", ls), ("use_mip", mip)):
            if value is not None:
                setattr(self, flag, bool(value))
        self._policy = None  # (kind, agent, env_config, meta) once loaded
        self._load_error: str | None = None

    def search(self) -> SearchPortfolio:
        """The policy-free search stages with this solver's switches and LNS settings."""
        return SearchPortfolio(ls=self.use_ls, mip=self.use_mip, neighbourhood=self.neighbourhood,
                               free_tasks=self.free_tasks, strategies=self.strategies,
                               lns_min_limit_s=LNS_MIN_LIMIT_S, together=self.whole_together,
                               turn=self.whole_turn)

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

    def _proposals(self, ci, budget: Budget, seed: int, best: Incumbent, stats: dict, t0: float):
        """Rollouts of the policy offered to ``best``; returns ``(pref, order key, meta)`` or Nones.

        Loading and the greedy rollout within :data:`POLICY_MAX_SHARE` of the time left; then, within
        :data:`POLICY_SHARE`, one POMO batch (multi-start x augmentations, :func:`rl.decode.decode`) and, with
        time to spare, ``samples`` sampled rollouts.
        """
        n = ci.num_tasks
        estimate = GREEDY_S_BASE + GREEDY_S_PER_TASK2 * n * n
        policy_only = not (self.use_qp or self.use_ls or self.use_mip)
        share, max_share = (1.0, 1.0) if policy_only else (POLICY_SHARE, POLICY_MAX_SHARE)
        loaded = self._policy is not None
        load_s = 0.0 if loaded else POLICY_LOAD_S
        stage_start = time.monotonic()
        left = max(0.0, budget.remaining() - RESERVE_S)
        greedy_stage_end = stage_start + max_share * left  # loading and the greedy rollout
        stage_end = stage_start + share * left  # the batches after it
        if stage_start + estimate + load_s > greedy_stage_end:
            stats["rl"] = {
                "skipped": "loading the policy and its greedy rollout would not fit in its share of the time",
                "greedy_estimate_s": round(estimate, 4),
            }
            return None, None, None
        try:
            torch_ok = budget.remaining() >= MIN_TORCH_BUDGET_S or "torch" in sys.modules
            load_start = time.monotonic()
            self.load(allow_torch=torch_ok)
            if not loaded:  # a loaded machine: the rollout slows down as the loading did
                estimate *= max(1.0, (time.monotonic() - load_start) / POLICY_LOAD_S)
        except Exception as exc:  # the pipeline goes on without the policy
            msg = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            stats["errors"].append(f"model load: {msg}")
            stats["rl"] = {"loaded": False}
            return None, None, None
        kind, agent, cfg, meta = self._policy
        from rl.decode import decode

        stats["rl"] = rl = {"policy": kind, "model_ready_s": round(time.perf_counter() - t0, 4),
                            "greedy_estimate_s": round(estimate, 4)}
        start = time.monotonic()
        end = start + max(0.0, budget.remaining() - RESERVE_S)
        if start + estimate > min(end, greedy_stage_end):
            rl["skipped"] = "the greedy rollout would not fit in the stage's share of the time after loading"
            return None, None, meta
        # the greedy rollout may run past the stage's end, up to GREEDY_SLACK times its estimate (a rollout
        # cut at its deadline is lost: at load 10-15 most greedy rollouts of 50 tasks were, after 1.5 s)
        greedy_end = min(end, max(greedy_stage_end, start + GREEDY_SLACK * estimate))
        runs = decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=greedy_end)
        greedy_s = max(time.monotonic() - start, 1e-3)
        # one multi-start batch sized to the time left of the stage (a batch cut by its deadline yields nothing:
        # it may run to the greedy part's end)
        deadline = min(end, max(stage_end, greedy_stage_end))
        rows = int((stage_end - time.monotonic()) / (MULTI_ROW_COST * greedy_s))
        starts = min(MULTI_STARTS, n, rows)
        augments = max(1, min(MULTI_AUGMENTS, rows // max(1, starts)))
        rl.update(starts=max(0, starts) if starts > 1 else 0, augments=augments if starts > 1 else 0)
        if runs[0].routes is not None and starts > 1:
            runs += decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=deadline, starts=starts,
                           augments=augments)
        # The K samples run as one batch (rollouts unfinished at the deadline are lost), so K shrinks
        # to what the time left affords.
        k = min(self.samples, int(samples_per_greedy(n) * (stage_end - time.monotonic()) / greedy_s))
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
        top = min(done, key=lambda d: (d.violations, d.objective))
        rl["best_objective"] = top.objective
        key = np.asarray(evaluate(ci, top.routes).completion, dtype=float)
        greedy = next((d.routes for d in runs[:1] if d.routes is not None), None)
        return freq / len(done), (top.routes, key, greedy), meta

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

    def _routing(self, ci, budget: Budget, seed: int, stats: dict, start=None, share: float = ROUTING_SHARE):
        """OR-Tools routing (one node per task, guided local search) on ``share`` of the time left: from its
        cheapest insertion, or with ``start`` (a plan) from that plan."""
        from solvers.routing import INSERTION_SHARE, RULE_START, TIME_MARGIN_S, RoutingSolver, insertion_seconds

        left = budget.remaining()
        if start is not None:
            give = share * left
            if give < TIME_MARGIN_S + ROUTING_SLACK_S:
                stats["routing"] = {"skipped": f"{give:.1f} s is too little for the model and a search"}
                return None
            sub = Budget(time_limit_s=give, deadline=time.monotonic() + give, workers=budget.workers,
                         deterministic=budget.deterministic)
            sol = RoutingSolver(first_solution=RULE_START, hint_routes=start).solve(ci, sub, seed=seed)
            stats["routing"] = {"status": sol.status, "objective": sol.objective, "start": "incumbent",
                                "seconds": round(sol.runtime_s, 3), "stop_reason": sol.stats.get("stop_reason"),
                                "plan_from": sol.stats.get("plan_from")}
            return None if sol.routes is None else [list(r) for r in sol.routes]
        need = insertion_seconds(ci.num_tasks, ci.num_agvs) / INSERTION_SHARE + TIME_MARGIN_S + ROUTING_SLACK_S
        give = max(ROUTING_SHARE * left, need)
        if give > ROUTING_MAX_SHARE * left:
            stats["routing"] = {"skipped": f"the insertion needs about {need:.1f} s of {left:.1f} s left"}
            return None
        sub = Budget(time_limit_s=give, deadline=time.monotonic() + give, workers=budget.workers,
                     deterministic=budget.deterministic)
        sol = RoutingSolver(insertion_only=True).solve(ci, sub, seed=seed)
        stats["routing"] = {"status": sol.status, "objective": sol.objective,
                            "start": sol.stats.get("first_solution"), "seconds": round(sol.runtime_s, 3),
                            "stop_reason": sol.stats.get("stop_reason")}
        return None if sol.routes is None else [list(r) for r in sol.routes]

    # ---------------------------------------------------------------- solve
    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        from solvers.rule import dispatch_shortest_first, fallback_solution, oversize

        rule_stats: dict = {}
        rule_routes = dispatch_shortest_first(ci, deadline=budget.deadline, stats=rule_stats)
        too_big = oversize(ci, budget)  # large inputs: the rule plan (n x n state, full distance matrix)
        if too_big or rule_stats:
            return fallback_solution(ci, budget, self.name, too_big or "the time limit cut the rule plan",
                                     seed=seed, t0=t0, routes=rule_routes, stats=rule_stats)
        exec_start = None
        if ci.instance.constraints.conflicts == "avoid":  # conflicts.md: the budget's last part scores plans
            from solvers import executed  # through the executor (imported only here: start-up)

            budget, exec_start = executed.reserve(ci, rule_routes, budget)
        search = self.search()
        best = Incumbent()
        best.offer(ci, rule_routes, "rule")
        first_s = process_age_s()  # the first incumbent, in seconds since the process started
        search.start(ci, budget)  # OR-Tools' import runs beside the policy and the first local search
        stats: dict = {"rule_objective": best.ev.objective, "first_incumbent_s": round(first_s, 4),
                       "checkpoint": str(self.checkpoint), "errors": [],
                       "switches": {"policy": self.use_policy, "qp": self.use_qp, "ls": self.use_ls,
                                    "mip": self.use_mip},
                       **search.new_stats(), "stop_reason": "time_limit", "timeline": []}
        proof: tuple[str, float | None] = ("", None)
        try:
            proof = self._search(ci, budget, seed, best, stats, t0, search)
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
            status, bound = NO_PROOF, None  # build_solution decides feasible / unknown
        routes, execution = best.routes, None
        if exec_start is not None:  # the conflict-free optimum stays the bound; a changed plan claims no proof
            from solvers import executed

            routes, execution = executed.finish(ci, best.routes, exec_start, seed, stats)
            status = status if routes == tuple(tuple(r) for r in best.routes) else NO_PROOF
            if bound is None:  # CP-SAT's conflict-free bound holds for the executed objective too
                bound = stats.get("full", {}).get("bound")
        return build_solution(ci, self.name, routes, status, bound=bound, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats, execution=execution)

    def _search(self, ci, budget: Budget, seed: int, best: Incumbent, stats: dict, t0: float,
                search: SearchPortfolio):
        """The policy's stages (proposals, QP), then the policy-free search from their candidates."""
        n = ci.num_tasks
        mark = Timeline(stats["timeline"], best, t0)
        mark("rule")
        rule_routes = best.routes
        pref = order = meta = None
        if self.use_policy and n and search.whole(ci):
            # CP-SAT proves these: its hint comes from local search, and the policy's load and
            # rollouts would take from the time that makes the proof
            stats["rl"] = {"skipped": f"at most {FULL_MAX_TASKS} tasks: CP-SAT solves the whole instance"}
        elif self.use_policy and n and budget.time_limit_s > self.policy_max_s_per_task * n:
            stats["rl"] = {"skipped": f"more than {self.policy_max_s_per_task:g} s per task: local search from the "
                                      "rule plan has the time to converge"}
        elif self.use_policy and n:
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
        routing_ok = self.use_routing and n >= ROUTING_MIN_TASKS and budget.remaining() >= ROUTING_MIN_S \
            and ci.instance.constraints.conflicts == "off"
        if routing_ok and n <= self.ls_first_max_tasks and (self.use_ls or self.use_mip):
            # local search first (the ls solver's start and stream), then guided local search from its plan,
            # then local search again from the best
            left = budget.remaining()
            first = Budget(time_limit_s=budget.time_limit_s, deadline=time.monotonic() + LS_FIRST_SHARE * left,
                           workers=budget.workers, deterministic=budget.deterministic, iterations=budget.iterations)
            search.run(ci, first, seed, best, stats, mark, [rule_routes] + candidates, pref=pref)
            routing_routes = self._routing(ci, budget, seed, stats, start=best.routes,
                                           share=ROUTING_AFTER_LS_SHARE)
            if routing_routes is not None:
                best.offer(ci, routing_routes, "routing")
                mark("routing")
            return search.run(ci, budget, seed + 1, best, stats, mark, [best.routes], pref=pref)
        if routing_ok:
            routing_routes = self._routing(ci, budget, seed, stats)
            if routing_routes is not None:
                best.offer(ci, routing_routes, "routing")
                candidates.append(routing_routes)
                mark("routing")
        if not (self.use_ls or self.use_mip):
            return ("", None)
        # the rule plan first: the portfolio keeps it as one arm (the ls solver's start)
        return search.run(ci, budget, seed, best, stats, mark, [rule_routes] + candidates, pref=pref)


class HybridLsFirstSolver(HybridSolver):
    """Variant: local search first, then OR-Tools' guided local search from its plan, then local search again, at
    every size (``hybrid`` does this up to ``ls_first_max_tasks`` tasks, above it the insertion comes first)."""

    name = "hybrid-lsfirst"
    ls_first_max_tasks = 10**9


class HybridInsertionFirstSolver(HybridSolver):
    """Ablation: the routing stage from OR-Tools' cheapest insertion before local search at every size."""

    name = "hybrid-insertfirst"
    ls_first_max_tasks = -1


class HybridQpSolver(HybridSolver):
    """Variant: ``hybrid`` with the QP allocation repair of the policy's preferences (out of the default: no gain)."""

    name = "hybrid-qp"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_qp = True


class HybridNoRoutingSolver(HybridSolver):
    """Ablation: ``hybrid`` without the OR-Tools routing stage among its starts."""

    name = "hybrid-norouting"
    use_routing = False


class HybridBesideSolver(HybridSolver):
    """Variant: on instances CP-SAT solves whole, CP-SAT runs beside the local search (one worker fewer) instead of
    in a pause of it."""

    name = "hybrid-beside"
    whole_together = "beside"


class HybridFixedTurnSolver(HybridSolver):
    """Ablation: on instances CP-SAT solves whole, CP-SAT's turn in the one local search after a fixed share of the
    time, not when the search has converged."""

    name = "hybrid-fixedturn"
    whole_turn = "share"


class HybridSerialSolver(HybridSolver):
    """Ablation: on instances CP-SAT solves whole, a local search, then CP-SAT, then a new local search."""

    name = "hybrid-serial"
    whole_together = False


class HybridPolicySolver(HybridSolver):
    """Variant: ``hybrid`` with the policy's greedy rollout among its starts at time limits of at most
    :data:`POLICY_MAX_S_PER_TASK` seconds per task (measured as ``hybrid`` in benchmarks/heldout-final2)."""

    name = "hybrid-policy"
    use_policy = True


class HybridNoPolicySolver(HybridSolver):
    """``hybrid`` under the name of the ablation runs of benchmarks/heldout-final2 (where ``hybrid`` was today's
    ``hybrid-policy``): no policy."""

    name = "hybrid-nopolicy"
    use_policy = False


class HybridRlSolver(HybridSolver):
    """Ablation: the policy's proposals only (best of greedy + K samples)."""

    name = "hybrid-rl"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_ls = use_mip = False


class HybridRlQpSolver(HybridSolver):
    """Ablation: the policy's proposals and the QP repair."""

    name = "hybrid-rl-qp"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_qp = True
    use_ls = use_mip = False


class HybridRlMipSolver(HybridSolver):
    """Ablation: the policy's proposals and CP-SAT (no local search)."""

    name = "hybrid-rl-mip"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_ls = False


class HybridNoLsSolver(HybridSolver):
    """Ablation: policy, QP and CP-SAT, without local search."""

    name = "hybrid-nols"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_qp = True
    use_ls = False


class HybridNoMipSolver(HybridSolver):
    """Ablation: policy and local search, without CP-SAT."""

    name = "hybrid-nomip"
    use_policy = True
    policy_max_s_per_task = float("inf")
    use_mip = False
