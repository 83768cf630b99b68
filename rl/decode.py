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
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from rl.env import DispatchVectorEnv, EnvConfig
from rl.np_policy import NEG, NumpyAgent

if TYPE_CHECKING:
    from rl.policy import Agent


@dataclass(frozen=True)
class Decoded:
    """Best schedule found for one instance.

    ``objective`` is the evaluator's objective of ``routes``; ``greedy_objective``
    that of the greedy schedule (None when it did not finish in time);
    ``finished`` counts the rollouts that completed.
    """

    routes: tuple[tuple[int, ...], ...] | None
    objective: float
    greedy_objective: float | None
    finished: int


def _numpy_chooser(agent: NumpyAgent, is_greedy: np.ndarray, seed: int) -> Callable:
    rng = np.random.default_rng(seed)
    any_sampled = not is_greedy.all()

    def choose(obs: dict, mask: np.ndarray) -> np.ndarray:
        logits = agent.logits(obs, mask)
        act = logits.argmax(axis=-1)
        if any_sampled:
            u = np.maximum(rng.random(logits.shape, dtype=np.float32), np.float32(1e-20))
            sampled = np.where(mask, logits - np.log(-np.log(u)), NEG).argmax(axis=-1)
            act = np.where(is_greedy, act, sampled)
        return act

    return choose


def _torch_chooser(agent: Agent, is_greedy: np.ndarray, seed: int) -> Callable:
    import torch

    from rl.policy import obs_to_tensors

    gen = torch.Generator().manual_seed(seed)
    greedy_t = torch.as_tensor(is_greedy)
    agent.eval()

    def choose(obs: dict, mask_np: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mask = torch.as_tensor(mask_np)
            logits, _ = agent.logits(obs_to_tensors(obs), mask)
            gumbel = -torch.log(-torch.log(torch.rand(logits.shape, generator=gen).clamp_min(1e-20)))
            sampled = torch.where(mask, logits + gumbel, torch.finfo(logits.dtype).min).argmax(dim=-1)
            return torch.where(greedy_t, logits.argmax(dim=-1), sampled).numpy()

    return choose


def decode(agent: NumpyAgent | Agent, instances: Sequence[CompiledInstance], env_config: EnvConfig, *,
           greedy: bool = True, samples: int = 0, seed: int = 0, deadline: float | None = None) -> list[Decoded]:
    """Greedy and/or ``samples`` sampled schedules per instance; keep the best of each.

    Parameters
    ----------
    agent
        The policy: a :class:`rl.np_policy.NumpyAgent` or a torch
        :class:`rl.policy.Agent` (evaluation mode is set here).
    instances
        Compiled instances; the padding grows to fit the largest one.
    greedy, samples
        One argmax rollout and ``samples`` sampled rollouts per instance.
    seed
        Seeds the sampling (Gumbel-max with a private generator: numpy's
        ``default_rng(seed)`` for a ``NumpyAgent``, a ``torch.Generator`` for a torch ``Agent``).
    deadline
        ``time.monotonic()`` after which no further step is taken; rollouts not
        finished by then are dropped.
    """
    if not greedy and samples < 1:
        raise ValueError("decode: need greedy=True or samples >= 1")
    cfg = dataclasses.replace(env_config, reward_scale=1.0, dynamic_penalty=False,
                              max_agvs=max([env_config.max_agvs] + [ci.num_agvs for ci in instances]),
                              max_tasks=max([env_config.max_tasks] + [ci.num_tasks for ci in instances]))
    per = int(greedy) + samples
    inst_idx = np.repeat(np.arange(len(instances)), per)
    is_greedy = np.tile(np.array([True] * int(greedy) + [False] * samples), len(instances))
    env = DispatchVectorEnv(instances, len(inst_idx), config=cfg, rewards=False)
    obs, info = env.reset(seed=seed, options={"instances": inst_idx})
    if isinstance(agent, NumpyAgent):
        choose = _numpy_chooser(agent, is_greedy, seed)
    else:
        choose = _torch_chooser(agent, is_greedy, seed)
    results: list[tuple | None] = [None] * len(inst_idx)
    while any(r is None for r in results):
        if deadline is not None and time.monotonic() > deadline:
            break
        act = choose(obs, info["action_mask"])
        obs, _, term, _, info = env.step(act)
        for r in np.flatnonzero(term).tolist():
            if results[r] is None:
                results[r] = (info["final_routes"][r], float(info["final_info"]["objective"][r]))
    out = []
    for i in range(len(instances)):
        rows = range(i * per, (i + 1) * per)
        done = [(results[r], bool(is_greedy[r])) for r in rows if results[r] is not None]
        g = next((res[1] for res, isg in done if isg), None)
        if not done:
            out.append(Decoded(None, float("inf"), None, 0))
            continue
        best = min(done, key=lambda x: x[0][1])[0]
        out.append(Decoded(best[0], best[1], g, len(done)))
    return out
