"""The attention policy's actor in numpy: inference without importing torch.

:class:`NumpyAgent` computes the masked pointer logits of
:meth:`rl.policy.Agent.logits` in float32 from the same weights: the token
embeddings (global, retire, AGVs, tasks), ``num_layers`` pre-norm
``nn.TransformerEncoderLayer`` blocks (``x + SelfAttention(LayerNorm(x))``,
then ``x + Linear(ReLU(Linear(LayerNorm(x))))``; multi-head attention with
the key-padding mask, ReLU, ``layer_norm_eps=1e-5``: the torch defaults the
policy uses), the final LayerNorm and the pointer head
``C tanh(q . k / sqrt(d))`` masked by the action mask. The critic is not
evaluated (inference needs only the actor); its weights are still checked.

Exactness: the last encoder layer is evaluated only for the tokens the
pointer head reads (the global, retire and deciding-AGV tokens and the task
tokens that some row may pick); keys and values still come from every real
token, so the logits equal the full forward up to float32 rounding
(``tests/rl/test_np_policy.py`` holds them equal to the torch ``Agent`` and
greedy decoding to the same actions).

:func:`load_policy` reads a checkpoint of :mod:`rl.checkpoint` with
``safetensors.numpy`` and its JSON config (never unpickled, never torch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rl.checkpoint import CheckpointError, load_checkpoint_arrays, model_state
from rl.config import PolicyConfig, args_from_dict
from rl.env import AGV_FEATURES, GLOBAL_FEATURES, TASK_FEATURES, EnvConfig

LAYER_NORM_EPS = 1e-5
"""``nn.LayerNorm`` / ``nn.TransformerEncoderLayer`` default."""
NEG = np.finfo(np.float32).min
"""The fill of masked logits (``torch.finfo(torch.float32).min`` in the torch policy)."""


def expected_shapes(cfg: PolicyConfig) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every weight of :class:`rl.policy.Agent` with config ``cfg``."""
    d, f = cfg.d_model, cfg.ff_mult * cfg.d_model
    shapes: dict[str, tuple[int, ...]] = {
        "agv_embed.weight": (d, AGV_FEATURES), "agv_embed.bias": (d,),
        "task_embed.weight": (d, TASK_FEATURES), "task_embed.bias": (d,),
        "glob_embed.weight": (d, GLOBAL_FEATURES), "glob_embed.bias": (d,),
        "retire": (d,),
        "norm.weight": (d,), "norm.bias": (d,),
        "query.weight": (d, 2 * d), "query.bias": (d,),
        "key.weight": (d, d), "key.bias": (d,),
        "critic.0.weight": (d, 3 * d), "critic.0.bias": (d,),
        "critic.2.weight": (d, d), "critic.2.bias": (d,),
        "critic.4.weight": (1, d), "critic.4.bias": (1,),
    }
    for i in range(cfg.num_layers):
        p = f"encoder.layers.{i}."
        shapes.update({
            p + "self_attn.in_proj_weight": (3 * d, d), p + "self_attn.in_proj_bias": (3 * d,),
            p + "self_attn.out_proj.weight": (d, d), p + "self_attn.out_proj.bias": (d,),
            p + "linear1.weight": (f, d), p + "linear1.bias": (f,),
            p + "linear2.weight": (d, f), p + "linear2.bias": (d,),
            p + "norm1.weight": (d,), p + "norm1.bias": (d,),
            p + "norm2.weight": (d,), p + "norm2.bias": (d,),
        })
    return shapes


def _layer_norm(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    mu = x.mean(axis=-1, keepdims=True)
    xc = x - mu
    var = np.mean(xc * xc, axis=-1, keepdims=True)
    return xc / np.sqrt(var + np.float32(LAYER_NORM_EPS)) * w + b


@dataclass(frozen=True)
class _Layer:
    w_in: np.ndarray  # (d, 3d), transposed in_proj_weight
    b_in: np.ndarray
    w_out: np.ndarray  # (d, d)
    b_out: np.ndarray
    w1: np.ndarray  # (d, f)
    b1: np.ndarray
    w2: np.ndarray  # (f, d)
    b2: np.ndarray
    n1w: np.ndarray
    n1b: np.ndarray
    n2w: np.ndarray
    n2b: np.ndarray


class NumpyAgent:
    """The actor of :class:`rl.policy.Agent` in float32 numpy.

    Parameters
    ----------
    params
        The ``Agent``'s ``state_dict`` as arrays (names without the
        checkpoint's ``model/`` prefix); every name and shape is checked.
    cfg
        The network shape.
    source
        Named in errors (the checkpoint path).

    Raises
    ------
    CheckpointError
        A weight missing, unexpected, of the wrong shape or not finite.
    """

    def __init__(self, params: dict[str, np.ndarray], cfg: PolicyConfig = PolicyConfig(),
                 source: str | None = None) -> None:
        if cfg.d_model % cfg.num_heads:
            raise CheckpointError(f"checkpoint: d_model {cfg.d_model} not divisible by num_heads {cfg.num_heads}",
                                  source)
        want = expected_shapes(cfg)
        missing = sorted(set(want) - set(params))
        extra = sorted(set(params) - set(want))
        if missing or extra:
            raise CheckpointError(f"checkpoint: weights do not fit the config (missing {missing}, "
                                  f"unexpected {extra})", source)
        p: dict[str, np.ndarray] = {}
        for name, shape in want.items():
            arr = np.asarray(params[name])
            if arr.shape != shape:
                raise CheckpointError(f"checkpoint: {name}: expected shape {shape}, got {tuple(arr.shape)}", source)
            if not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)):
                raise CheckpointError(f"checkpoint: {name}: expected finite floats", source)
            p[name] = np.ascontiguousarray(arr, dtype=np.float32)
        self.cfg = cfg
        d = cfg.d_model
        self._d, self._h, self._hd = d, cfg.num_heads, d // cfg.num_heads
        self._agv_w, self._agv_b = p["agv_embed.weight"].T.copy(), p["agv_embed.bias"]
        self._task_w, self._task_b = p["task_embed.weight"].T.copy(), p["task_embed.bias"]
        self._glob_w, self._glob_b = p["glob_embed.weight"].T.copy(), p["glob_embed.bias"]
        self._retire = p["retire"]
        self._layers = []
        for i in range(cfg.num_layers):
            q = f"encoder.layers.{i}."
            self._layers.append(_Layer(
                p[q + "self_attn.in_proj_weight"].T.copy(), p[q + "self_attn.in_proj_bias"],
                p[q + "self_attn.out_proj.weight"].T.copy(), p[q + "self_attn.out_proj.bias"],
                p[q + "linear1.weight"].T.copy(), p[q + "linear1.bias"],
                p[q + "linear2.weight"].T.copy(), p[q + "linear2.bias"],
                p[q + "norm1.weight"], p[q + "norm1.bias"], p[q + "norm2.weight"], p[q + "norm2.bias"]))
        self._norm_w, self._norm_b = p["norm.weight"], p["norm.bias"]
        self._q_w, self._q_b = p["query.weight"].T.copy(), p["query.bias"]
        self._k_w, self._k_b = p["key.weight"].T.copy(), p["key.bias"]
        self._scale = np.float32(1.0 / math.sqrt(self._hd))

    # -- encoder ---------------------------------------------------------------------
    def _attend(self, lay: _Layer, x: np.ndarray, key_bias: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """``x + SelfAttention(LayerNorm(x))`` for query tokens ``rows`` (all when None)."""
        B, T, d = x.shape
        H, hd = self._h, self._hd
        y = _layer_norm(x, lay.n1w, lay.n1b)
        kv = y @ lay.w_in[:, d:] + lay.b_in[d:]  # (B, T, 2d)
        k = kv[..., :d].reshape(B, T, H, hd).transpose(0, 2, 3, 1)  # (B, H, hd, T)
        v = kv[..., d:].reshape(B, T, H, hd).transpose(0, 2, 1, 3)  # (B, H, T, hd)
        if rows is not None:
            x = x[:, rows]
            y = y[:, rows]
        Q = x.shape[1]
        q = (y @ lay.w_in[:, :d] + lay.b_in[:d]) * self._scale
        q = q.reshape(B, Q, H, hd).transpose(0, 2, 1, 3)  # (B, H, Q, hd)
        s = q @ k + key_bias  # (B, H, Q, T)
        s -= s.max(axis=-1, keepdims=True)
        np.exp(s, out=s)
        s /= s.sum(axis=-1, keepdims=True)
        o = (s @ v).transpose(0, 2, 1, 3).reshape(B, Q, d)
        return x + (o @ lay.w_out + lay.b_out)

    @staticmethod
    def _feed_forward(lay: _Layer, x: np.ndarray) -> np.ndarray:
        y = _layer_norm(x, lay.n2w, lay.n2b)
        hdn = y @ lay.w1 + lay.b1
        np.maximum(hdn, 0.0, out=hdn)
        return x + (hdn @ lay.w2 + lay.b2)

    def logits(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
        """Masked pointer logits (B, N + 1), retire last, as :meth:`rl.policy.Agent.logits` (float32).

        ``obs`` is the observation batch of :mod:`rl.env` (``agv`` (B, M, Fa),
        ``task`` (B, N, Ft), ``glob`` (B, G), ``agv_mask`` (B, M),
        ``task_mask`` (B, N), ``decider`` (B,)); ``mask`` (B, N + 1) is the
        action mask. Masked entries hold ``float32`` min.
        """
        agv = np.asarray(obs["agv"], dtype=np.float32)
        task = np.asarray(obs["task"], dtype=np.float32)
        glob = np.asarray(obs["glob"], dtype=np.float32)
        mask = np.asarray(mask, dtype=bool)
        B, M = agv.shape[:2]
        N = task.shape[1]
        if mask.shape != (B, N + 1):
            raise ValueError(f"mask: expected shape {(B, N + 1)}, got {mask.shape}")
        brow = np.arange(B)
        dec = np.asarray(obs["decider"], dtype=np.int64)
        if self.cfg.global_state:
            agv_real = np.asarray(obs["agv_mask"], dtype=bool)
        else:
            agv_real = np.zeros((B, M), dtype=bool)
            agv_real[brow, dec] = True
        task_real = np.asarray(obs["task_mask"], dtype=bool)
        d = self._d
        x = np.empty((B, 2 + M + N, d), dtype=np.float32)
        x[:, 0] = glob @ self._glob_w + self._glob_b
        x[:, 1] = self._retire
        x[:, 2:2 + M] = agv @ self._agv_w + self._agv_b
        x[:, 2 + M:] = task @ self._task_w + self._task_b
        real = np.concatenate([np.ones((B, 2), dtype=bool), agv_real, task_real], axis=1)
        key_bias = np.where(real, np.float32(0.0), np.float32(-np.inf)).astype(np.float32)[:, None, None, :]

        # The last layer only for the tokens the pointer head reads: global, retire, the
        # decider (per row: a gather after the layer) and every task some row may pick.
        cols = np.flatnonzero(mask[:, :N].any(axis=0))
        udec = np.unique(dec)
        rows = np.concatenate([[0, 1], 2 + udec, 2 + M + cols])
        for lay in self._layers[:-1]:
            x = self._feed_forward(lay, self._attend(lay, x, key_bias, None))
        lay = self._layers[-1]
        h = self._feed_forward(lay, self._attend(lay, x, key_bias, rows))
        h = _layer_norm(h, self._norm_w, self._norm_b)  # (B, 2 + U + C, d)
        U = len(udec)
        h_glob, h_ret = h[:, 0], h[:, 1]
        h_dec = h[brow, 2 + np.searchsorted(udec, dec)]
        h_task = h[:, 2 + U:]

        q = np.concatenate([h_dec, h_glob], axis=-1) @ self._q_w + self._q_b  # (B, d)
        k = np.concatenate([h_task, h_ret[:, None]], axis=1) @ self._k_w + self._k_b  # (B, C + 1, d)
        score = np.einsum("bd,bnd->bn", q, k) / np.float32(math.sqrt(d))
        picked = np.float32(self.cfg.tanh_clip) * np.tanh(score)
        out = np.full((B, N + 1), NEG, dtype=np.float32)
        out[:, cols] = picked[:, :-1]
        out[:, N] = picked[:, -1]
        return np.where(mask, out, NEG)


def load_policy(stem: str | Path) -> tuple[NumpyAgent, EnvConfig]:
    """The numpy actor and environment config of a checkpoint (safetensors + JSON; never pickle, never torch).

    Raises
    ------
    CheckpointError
        A missing / non-safetensors / non-JSON file, or weights that do not fit the config.
    InputError
        A config with an unknown key or a wrong type.
    """
    tensors, meta = load_checkpoint_arrays(stem)
    args = args_from_dict(meta.get("config", {}), str(stem))
    agent = NumpyAgent(model_state(tensors), args.policy_config(), source=str(stem))
    return agent, args.env_config()
