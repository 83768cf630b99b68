"""Run a trained policy on instances: greedy decoding and batched sampling.

All rollouts of a call share one :class:`rl.env.DispatchVectorEnv`, so the
greedy schedule and ``samples`` sampled schedules of every instance are built
in one batch, one policy forward per decision step.

The policy is either the numpy actor :class:`rl.np_policy.NumpyAgent`
(inference: this module never imports torch for it; sampling is Gumbel-max
with ``np.random.default_rng(seed)``) or the torch :class:`rl.policy.Agent`
(training and evaluation code; torch is imported only on that path, and its
sampling keeps its ``torch.Generator`` so earlier recorded figures
reproduce). Greedy decoding takes the same actions with either.

For the numpy objective-aware actor the rollouts run in :mod:`rl.fast_decode`
(the same batch, the same actions and draws, without stepping the environment;
:func:`rl.fast_decode.applies` says when); ``decode(..., fast=False)`` keeps
the environment loop, the reference it is tested against.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from rl import fast_decode
from rl.env import DispatchVectorEnv, EnvConfig
from rl.np_policy import NEG, NumpyAgent

if TYPE_CHECKING:
    from rl.policy import Agent


@dataclass(frozen=True)
class Decoded:
    """Best schedule found for one instance.

    ``objective`` is the evaluator's objective of ``routes`` and ``violations``
    the number of hard constraints it breaks (the best rollout is the least by
    :func:`hybrid_sched.evaluator.plan_key`: fewer violations, then objective);
    ``greedy_objective`` that of the plain greedy schedule (None when it did not
    run or finish in time); ``finished`` counts the rollouts that completed.
    """

    routes: tuple[tuple[int, ...], ...] | None
    objective: float
    greedy_objective: float | None
    finished: int
    violations: int = 0


@dataclass(frozen=True)
class Rollouts:
    """What each rollout of one instance does (one row each of the batch).

    ``greedy`` argmax (else sampled); ``start``: at the first decision take the
    ``start``-th best action by the policy's own logits (POMO multi-start; -1:
    no forcing; 0 is the plain greedy choice); ``augment``: the row's
    augmentation (``rl.env.DispatchVectorEnv`` ``augment``: symmetry of the
    positions, and above 7 the AGVs' tie order too).
    """

    greedy: np.ndarray
    start: np.ndarray
    augment: np.ndarray

    @staticmethod
    def plan(greedy: bool, samples: int, starts: int = 0, augments: int = 1) -> Rollouts:
        """The greedy rollout, ``samples`` sampled ones, then ``starts x augments`` forced-start greedy ones
        (start 0 with augmentation 0 is the greedy rollout itself, so it is not repeated)."""
        g, st, au = [], [], []
        if greedy:
            g, st, au = [True], [-1], [0]
        g += [False] * samples
        st += [-1] * samples
        au += [0] * samples
        for a in range(max(1, augments) if starts else 0):
            for k in range(starts):
                if greedy and a == 0 and k == 0:
                    continue
                g.append(True)
                st.append(k)
                au.append(a)
        return Rollouts(np.array(g, dtype=bool), np.array(st, dtype=np.int64), np.array(au, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.greedy)


_forced = fast_decode.forced


def _numpy_chooser(agent, is_greedy: np.ndarray, seed: int, start: np.ndarray) -> Callable:
    rng = np.random.default_rng(seed)
    any_sampled = not is_greedy.all()
    forcing = (start >= 0).any()
    first = [True]

    def choose(obs: dict, mask: np.ndarray) -> np.ndarray:
        logits = agent.logits(obs, mask)
        act = logits.argmax(axis=-1)
        if any_sampled:
            u = np.maximum(rng.random(logits.shape, dtype=np.float32), np.float32(1e-20))
            sampled = np.where(mask, logits - np.log(-np.log(u)), NEG).argmax(axis=-1)
            act = np.where(is_greedy, act, sampled)
        if first[0] and forcing:
            act = np.where(start >= 0, _forced(logits, mask, start), act)
        first[0] = False
        return act

    return choose


def _torch_chooser(agent: Agent, is_greedy: np.ndarray, seed: int, start: np.ndarray) -> Callable:
    import torch

    from rl.policy import obs_to_tensors

    gen = torch.Generator().manual_seed(seed)
    greedy_t = torch.as_tensor(is_greedy)
    forcing = (start >= 0).any()
    first = [True]
    agent.eval()

    def choose(obs: dict, mask_np: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mask = torch.as_tensor(mask_np)
            logits, _ = agent.logits(obs_to_tensors(obs), mask)
            gumbel = -torch.log(-torch.log(torch.rand(logits.shape, generator=gen).clamp_min(1e-20)))
            sampled = torch.where(mask, logits + gumbel, torch.finfo(logits.dtype).min).argmax(dim=-1)
            act = torch.where(greedy_t, logits.argmax(dim=-1), sampled).numpy()
        if first[0] and forcing:
            act = np.where(start >= 0, _forced(logits.numpy(), mask_np, start), act)
        first[0] = False
        return act

    return choose


def decode(agent: NumpyAgent | Agent, instances: Sequence[CompiledInstance], env_config: EnvConfig, *,
           greedy: bool = True, samples: int = 0, seed: int = 0, deadline: float | None = None,
           starts: int = 0, augments: int = 1, fast: bool = True) -> list[Decoded]:
    """Greedy, sampled and multi-start rollouts per instance, all in one batch; keep the best of each.

    Parameters
    ----------
    agent
        The policy: a numpy actor (:func:`rl.np_policy.load_policy`) or a torch
        :class:`rl.policy.Agent` / :class:`rl.policy.ObjectiveAgent` (evaluation mode is set here).
    instances
        Compiled instances; the padding grows to fit the largest one.
    greedy, samples
        One argmax rollout and ``samples`` sampled rollouts per instance.
    starts, augments
        POMO-style multi-start: ``starts`` greedy rollouts forced to different
        first decisions (the policy's best, second best, ... first action) on
        each of ``augments`` augmentations of the instance (:class:`Rollouts`);
        the rollout of start 0 on augmentation 0 is the greedy one.
    seed
        Seeds the sampling (Gumbel-max with a private generator: numpy's
        ``default_rng(seed)`` for a numpy actor, a ``torch.Generator`` for a torch one).
    deadline
        ``time.monotonic()`` after which no further step is taken; rollouts not
        finished by then are dropped.
    fast
        Take the loop of :mod:`rl.fast_decode` where it applies (the numpy
        objective-aware actor, :func:`rl.fast_decode.applies`): the same
        actions without stepping the environment. False: always the
        environment loop (the reference).
    """
    plan = Rollouts.plan(greedy, samples, starts, augments)
    if len(plan) == 0:
        raise ValueError("decode: need greedy=True, samples >= 1 or starts >= 1")
    cfg = dataclasses.replace(env_config, reward_scale=1.0, dynamic_penalty=False,
                              max_agvs=max([env_config.max_agvs] + [ci.num_agvs for ci in instances]),
                              max_tasks=max([env_config.max_tasks] + [ci.num_tasks for ci in instances]))
    per = len(plan)
    inst_idx = np.repeat(np.arange(len(instances)), per)
    is_greedy = np.tile(plan.greedy, len(instances))
    start = np.tile(plan.start, len(instances))
    augment = np.tile(plan.augment, len(instances)) if plan.augment.any() else None
    if fast and fast_decode.applies(agent, cfg):
        results = fast_decode.rollouts(agent, instances, cfg, inst_idx, is_greedy, start, augment, seed,
                                       deadline)[0]
    else:
        results = _env_rollouts(agent, instances, cfg, inst_idx, is_greedy, start, augment, seed, deadline)
    out = []
    for i in range(len(instances)):
        rows = range(i * per, (i + 1) * per)
        done = [(results[r], r - i * per) for r in rows if results[r] is not None]
        g = next((res[1] for res, k in done if plan.greedy[k] and plan.start[k] < 0), None)
        if not done:
            out.append(Decoded(None, float("inf"), None, 0))
            continue
        best = min(done, key=lambda x: (x[0][2], x[0][1], x[1]))[0]  # plan_key, then the first such rollout
        out.append(Decoded(best[0], best[1], g, len(done), best[2]))
    return out


def _env_rollouts(agent, instances, cfg, inst_idx, is_greedy, start, augment, seed, deadline) -> list[tuple | None]:
    """The rollouts by stepping :class:`rl.env.DispatchVectorEnv`: per row ``(routes, objective, violations)``
    or None (not finished by the deadline)."""
    env = DispatchVectorEnv(instances, len(inst_idx), config=cfg, rewards=False)
    options = {"instances": inst_idx}
    if augment is not None:
        options["augment"] = augment
    obs, info = env.reset(seed=seed, options=options)
    torch_agent = type(agent).__module__ == "rl.policy"
    chooser = _torch_chooser if torch_agent else _numpy_chooser
    choose = chooser(agent, is_greedy, seed, start)
    results: list[tuple | None] = [None] * len(inst_idx)
    pending = len(inst_idx)
    while pending:
        if deadline is not None and time.monotonic() > deadline:
            break
        act = choose(obs, info["action_mask"])
        obs, _, term, _, info = env.step(act)
        for r in np.flatnonzero(term).tolist():
            if results[r] is None:
                fin = info["final_info"]
                results[r] = (info["final_routes"][r], float(fin["objective"][r]), int(fin["violations"][r]))
                pending -= 1
    return results
