"""The ``rl`` solver: a trained dispatch policy, greedy, multi-start and sampled, within the budget.

Loads a checkpoint (safetensors weights + JSON config; default the shipped
``rl/models/default``, or ``model_dir``: a ``hybrid-sched train`` run folder,
``hybrid-sched solve --model DIR``) into the numpy actor (no torch import),
builds the greedy schedule, then in one batch the POMO-style multi-start
rollouts (``starts`` greedy rollouts forced to different first decisions on
each of ``augments`` augmentations: position symmetries and AGV tie orders,
:func:`rl.decode.decode`), then, while the budget allows, up to ``samples``
sampled schedules, and keeps the best by :func:`hybrid_sched.evaluator.plan_key`
(fewer broken hard constraints, then objective). The samples run in batches sized to the time left (a
batch cut by the deadline yields nothing; the first batch is sized by the
greedy rollout's time, later ones by the measured time per sampled
rollout). Loading the weights runs in a background thread started by the
constructor, so it overlaps with reading the instance; when it (or the
decoding) has not finished within the budget, the solver returns the
``rule`` schedule instead, with ``stats["fallback"] = "rule"``, so the time
limit holds (the rule schedule is built first, so even on 1000 tasks it
never runs after the limit). The result goes through
:func:`hybrid_sched.solution.build_solution`: ``feasible`` when the evaluator
finds no broken hard constraint, else ``unknown``; never ``optimal``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.solution import NO_PROOF, Solution, build_solution
from solvers.base import Budget

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "default"
RESERVE_S = 0.05
"""Seconds kept back from the budget for building the solution."""
SAMPLE_BATCH = 128
"""Most sampled rollouts in one batch (a batch cut by the deadline yields nothing)."""
DETERMINISTIC_SAMPLES = 64
"""Sampled rollouts with a deterministic budget: one batch of at most this many, whatever the clock."""
MULTI_START_ROW_COST = 1 / 4
"""Estimated cost of one row of the multi-start batch, as a share of the greedy rollout's. With ``rl.fast_decode``
(benchmarks/rl-inference, load 3.2-3.7): 160 rows took 3.76 s CPU against 0.102 s for the greedy rollout on 200
tasks x 20 AGVs (0.23 each), 96 rows 0.057 s on 12 x 4; the env loop's 1/6 and 1/16 (benchmarks/rl-objective) made
1/8 too low once greedy got 3x faster and the rows 1.8x, and a batch cut by the deadline yields nothing."""
SAMPLE_MARGIN = 1.25
"""A batch of k sampled rollouts starts only when k * SAMPLE_MARGIN times the estimated cost of one is left."""
DEFAULT_SAMPLES = 65536
"""Default most sampled rollouts: more than any budget of a few seconds runs on a small instance, so the budget
decides (1024 ran out in 0.4 s of a 2 s budget on 8-12 tasks; benchmarks/rl-quality)."""


class _Tempered:
    """A numpy actor whose logits are divided by ``temperature`` (for sampling; argmax and the ranking of the
    multi-start first decisions are unchanged)."""

    def __init__(self, agent, temperature: float) -> None:
        self._agent, self._t = agent, float(temperature)

    def logits(self, obs, mask):
        return self._agent.logits(obs, mask) / self._t

    def __getattr__(self, name):
        return getattr(self._agent, name)


class RlSolver:
    """Greedy plus best-of-``samples`` decoding of a trained policy.

    Parameters
    ----------
    checkpoint
        Path stem (or ``.safetensors`` / ``.json`` path) of the checkpoint.
    samples
        Sampled schedules after the greedy and multi-start ones (0: none); at most
        this many (default :data:`DEFAULT_SAMPLES`), as many as the time left allows (``stats["samples_run"]``), in
        batches of at most :data:`SAMPLE_BATCH`; with a deterministic budget one
        batch of at most :data:`DETERMINISTIC_SAMPLES`.
    starts, augments
        Multi-start rollouts: ``min(starts, number of tasks)`` first decisions
        on each of ``augments`` augmentations (0 starts: none).
    model_dir
        A ``hybrid-sched train`` run folder (its ``model.*``) or a checkpoint
        stem, instead of ``checkpoint`` (``solve --model DIR``).
    temperature
        Softmax temperature of the sampled rollouts (1: the policy's own distribution; above 1 flatter).
    range_masks
        On an instance with range limits (``max_distance``), every other sampled batch (and a second greedy
        rollout) is decoded with the environment's feasibility masks (:func:`rl.env.feasibility_masks`: no
        task that takes the decider past its range while another is allowed, no action that breaks a hard
        deadline for sure); the evaluator keeps the best of both. Off by default (the ``rl-rangemask`` variant):
        on the range-limited tuning suite at 2 s it won 2, tied 16 and lost 6 of 24 against the model's own
        configuration (geometric mean 1.017x, ``benchmarks/rl-range``).
    """

    name = "rl"

    def __init__(self, checkpoint: str | Path | None = None, samples: int = DEFAULT_SAMPLES, starts: int = 20,
                 augments: int = 8, model_dir: str | Path | None = None, temperature: float = 1.0,
                 range_masks: bool = False) -> None:
        if samples < 0 or starts < 0 or augments < 1:
            raise ValueError(f"samples, starts: must be >= 0 and augments >= 1, got {samples}, {starts}, {augments}")
        if not temperature > 0:
            raise ValueError(f"temperature: must be > 0, got {temperature}")
        self.temperature = float(temperature)
        self.range_masks = bool(range_masks)
        if model_dir is not None:
            from rl.checkpoint import resolve_model

            checkpoint = resolve_model(model_dir)
        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.samples = int(samples)
        self.starts, self.augments = int(starts), int(augments)
        self._loaded = None
        self._load_error: BaseException | None = None
        self._loader = threading.Thread(target=self._load, name="rl-model-load", daemon=True)
        self._loader.start()

    def _load(self) -> None:
        try:
            from rl.np_policy import load_policy

            self._loaded = load_policy(self.checkpoint)
        except BaseException as exc:  # re-raised in solve(), on the caller's thread
            self._load_error = exc

    def _fallback(self, ci: CompiledInstance, routes, t0: float, seed: int, stats: dict, why: str) -> Solution:
        stats = {**stats, "fallback": "rule", "fallback_reason": why, "stop_reason": "time_limit"}
        return build_solution(ci, self.name, routes, NO_PROOF, runtime_s=time.perf_counter() - t0, seed=seed,
                              stats=stats)

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        from solvers.rule import dispatch_shortest_first

        t0 = time.perf_counter()
        from solvers.rule import fallback_solution, oversize

        too_big = oversize(ci, budget)  # the policy's padded state is n x n
        if too_big:
            return fallback_solution(ci, budget, self.name, too_big, seed=seed, t0=t0)
        # The fallback first: on 1000 tasks it takes 0.2 s, which must not come after the time limit.
        rule_routes = dispatch_shortest_first(ci, deadline=budget.deadline)
        self._loader.join(timeout=max(0.0, budget.remaining() - RESERVE_S))
        if self._load_error is not None:
            raise self._load_error
        if self._loaded is None:
            return self._fallback(ci, rule_routes, t0, seed, {"checkpoint": str(self.checkpoint)},
                                  "the model was still loading when the time limit came")
        from rl.decode import decode

        agent, cfg = self._loaded
        deadline = time.monotonic() + max(0.0, budget.remaining() - RESERVE_S)
        t_greedy = time.monotonic()
        best = decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=deadline)[0]
        per_rollout = max(time.monotonic() - t_greedy, 1e-6)
        greedy_obj = best.greedy_objective
        finished = best.finished
        starts, augments = min(self.starts, ci.num_tasks), self.augments
        if not budget.deterministic:  # as many rows as the time left fits: fewer augmentations first, then starts
            rows = int((deadline - time.monotonic()) / (SAMPLE_MARGIN * per_rollout * MULTI_START_ROW_COST))
            augments = max(1, min(augments, rows // max(1, starts)))
            starts = min(starts, rows // augments)
        multi = starts * augments - 1 if starts > 1 else 0
        # The multi-start batch comes before any sample (it is the stronger search per rollout).
        if best.routes is not None and multi > 0 and time.monotonic() < deadline:
            t_multi = time.monotonic()
            many = decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=deadline, starts=starts,
                          augments=augments)[0]
            per_rollout = max((time.monotonic() - t_multi) / (multi + 1), 1e-6)
            finished += many.finished - 1 if many.routes is not None else 0
            if many.routes is not None and (many.violations, many.objective) < (best.violations, best.objective):
                best = many
        else:
            multi = 0
        # Range limits are soft, and the policy often runs past them: half the sampled batches (and one more
        # greedy rollout) keep to them through the feasibility masks, which run in the environment loop
        masked = None
        if self.range_masks and not cfg.feasibility_masks and any(math.isfinite(float(d)) for d in ci.max_distance):
            masked = dataclasses.replace(cfg, feasibility_masks=True, range_mask=True)
        configs = [cfg] if masked is None else [cfg, masked]
        costs = [per_rollout] * len(configs)  # measured seconds per rollout, per configuration
        if masked is not None and best.routes is not None and time.monotonic() < deadline:
            t_masked = time.monotonic()
            other = decode(agent, [ci], masked, greedy=True, samples=0, seed=seed, deadline=deadline)[0]
            costs[1] = max(time.monotonic() - t_masked, 1e-6)
            finished += other.finished
            if other.routes is not None and (other.violations, other.objective) < (best.violations, best.objective):
                best = other
        # A batch cut by the deadline yields nothing, so each batch holds only as many rollouts
        # as SAMPLE_MARGIN times their measured cost fits in the time left (first estimate: the
        # greedy rollout; a batch of k costs up to k of them, the attention is not amortised).
        run, batch, masked_run = 0, 0, 0
        while best.routes is not None and run < self.samples:
            which = batch % len(configs)
            per_rollout = costs[which]
            k = min(self.samples - run, SAMPLE_BATCH,
                    int((deadline - time.monotonic()) / (SAMPLE_MARGIN * per_rollout)))
            if budget.deterministic:  # one batch: the result must not depend on the clock
                if batch:
                    break
                k = min(self.samples, DETERMINISTIC_SAMPLES)
            if k < 1:
                break
            t_batch = time.monotonic()
            sampler = agent if self.temperature == 1.0 else _Tempered(agent, self.temperature)
            sampled = decode(sampler, [ci], configs[which], greedy=False, samples=k, seed=seed + batch,
                             deadline=deadline)[0]
            costs[which] = max((time.monotonic() - t_batch) / k, 1e-6)
            run, batch = run + k, batch + 1
            masked_run += k if which else 0
            finished += sampled.finished
            if sampled.routes is not None and (sampled.violations, sampled.objective) < (best.violations,
                                                                                         best.objective):
                best = sampled
        stats = {"checkpoint": str(self.checkpoint), "greedy_objective": greedy_obj, "samples": self.samples,
                 "temperature": self.temperature,
                 "samples_run": run, "sample_batches": batch, "multi_start_rollouts": multi,
                 "range_masked_samples": masked_run if masked is not None else None,
                 "starts": starts, "augments": augments, "rollouts_finished": finished,
                 "stop_reason": "complete" if run == self.samples or budget.deterministic and run else "time_limit"}
        if best.routes is None:
            return self._fallback(ci, rule_routes, t0, seed, stats, "no rollout finished within the time limit")
        return build_solution(ci, self.name, best.routes, NO_PROOF, runtime_s=time.perf_counter() - t0, seed=seed,
                              stats=stats)


class RlRangeMaskSolver(RlSolver):
    """Variant: ``rl`` with range-masked rollouts on range-limited instances (``range_masks=True``)."""

    name = "rl-rangemask"

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("range_masks", True)
        super().__init__(*args, **kwargs)
