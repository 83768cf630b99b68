"""Loading a trained torch policy: the checkpoint's weights into an :class:`rl.policy.Agent`.

Kept apart from the trainer (:mod:`rl.train`) so that the tools that only
read a model (:mod:`rl.compare`, :mod:`rl.bench_infer`, the hybrid's torch
path) do not import the training loop, and the trainer does not import them
back. Torch is imported with this module; the numpy inference path
(:func:`rl.np_policy.load_policy`) needs neither.
"""

from __future__ import annotations

from pathlib import Path

from hybrid_sched.errors import InputError
from rl.checkpoint import load_checkpoint, model_state, resolve_model  # noqa: F401  (re-exported)
from rl.config import Args, args_from_dict
from rl.policy import Agent, make_agent


def load_agent(stem: str | Path | None = None, model_dir: str | Path | None = None) -> tuple[Agent, Args]:
    """The policy and training config of a checkpoint (safetensors + JSON, never pickle).

    ``model_dir`` (a ``hybrid-sched train`` run folder, :func:`resolve_model`) takes the place of ``stem``
    when given. The network is :class:`rl.policy.Agent` or, for a ``features = "v2"`` checkpoint,
    :class:`rl.policy.ObjectiveAgent`.
    """
    if model_dir is not None:
        stem = resolve_model(model_dir)
    if stem is None:
        raise InputError("load_agent: a checkpoint stem or model_dir is required")
    tensors, meta = load_checkpoint(stem)
    args = args_from_dict(meta.get("config", {}), str(stem))
    agent = make_agent(args.policy_config())
    try:
        agent.load_state_dict(model_state(tensors))
    except RuntimeError as exc:
        raise InputError(f"checkpoint: weights do not fit the config ({exc})", str(stem)) from None
    agent.eval()
    return agent, args
