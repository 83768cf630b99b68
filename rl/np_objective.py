"""The objective-aware policy's actor in numpy (:class:`rl.policy.ObjectiveAgent`, ``arch = "v2"``).

The same function as the torch module up to float32 rounding
(``tests/rl/test_np_policy.py`` holds the logits together): the static
encoder (embeddings, pre-norm ``nn.TransformerEncoderLayer`` blocks with the
key-padding mask, ReLU, LayerNorm eps 1e-5, final LayerNorm) and the per-step
head (dynamic MLPs added to the cached tokens, context, one multi-head
glimpse, pointer ``C tanh(q . k / sqrt(d))``). The critic is not evaluated.

The encoding of a row is cached and reused while the row's static features
stay the same (checked per row, exactly), so a rollout encodes each instance
once; :meth:`NumpyObjectiveAgent.head` takes the encoded tokens directly (the
fast decoder of :mod:`rl.fast_decode`).
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_sched._platform import one_blas_thread
from rl import features as f
from rl.checkpoint import CheckpointError
from rl.config import PolicyConfig

LAYER_NORM_EPS = 1e-5
NEG = np.finfo(np.float32).min


def expected_shapes_v2(cfg: PolicyConfig) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every weight of :class:`rl.policy.ObjectiveAgent` with config ``cfg``."""
    d, ff = cfg.d_model, cfg.ff_mult * cfg.d_model
    shapes: dict[str, tuple[int, ...]] = {
        "glob_embed.weight": (d, f.GLOBAL_STATIC), "glob_embed.bias": (d,),
        "agv_embed.weight": (d, f.AGV_STATIC), "agv_embed.bias": (d,),
        "task_embed.weight": (d, f.TASK_STATIC), "task_embed.bias": (d,),
        "retire": (d,), "norm.weight": (d,), "norm.bias": (d,),
        "agv_dyn.0.weight": (d, f.AGV_DYNAMIC), "agv_dyn.0.bias": (d,),
        "agv_dyn.2.weight": (d, d), "agv_dyn.2.bias": (d,),
        "task_dyn.0.weight": (d, f.TASK_DYNAMIC), "task_dyn.0.bias": (d,),
        "task_dyn.2.weight": (d, d), "task_dyn.2.bias": (d,),
        "glob_dyn.weight": (d, f.GLOBAL_DYNAMIC), "glob_dyn.bias": (d,),
        "context.weight": (d, 2 * d), "context.bias": (d,),
        "glimpse_kv.weight": (2 * d, d), "glimpse_kv.bias": (2 * d,),
        "glimpse_out.weight": (d, d), "glimpse_out.bias": (d,),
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
            p + "linear1.weight": (ff, d), p + "linear1.bias": (ff,),
            p + "linear2.weight": (d, ff), p + "linear2.bias": (d,),
            p + "norm1.weight": (d,), p + "norm1.bias": (d,),
            p + "norm2.weight": (d,), p + "norm2.bias": (d,),
        })
    return shapes


def _layer_norm(x: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    mu = x.mean(axis=-1, keepdims=True)
    xc = x - mu
    var = (xc * xc).mean(axis=-1, keepdims=True)
    return xc / np.sqrt(var + np.float32(LAYER_NORM_EPS)) * g + b


def _softmax(s: np.ndarray) -> np.ndarray:
    s = s - s.max(axis=-1, keepdims=True)
    np.exp(s, out=s)
    s /= s.sum(axis=-1, keepdims=True)
    return s


class NumpyObjectiveAgent:
    """The actor of :class:`rl.policy.ObjectiveAgent` in float32 numpy.

    Parameters
    ----------
    params
        The module's ``state_dict`` as arrays; every name and shape is checked.
    cfg
        The network shape (``arch = "v2"``).
    source
        Named in errors (the checkpoint path).
    """

    def __init__(self, params: dict[str, np.ndarray], cfg: PolicyConfig, source: str | None = None) -> None:
        if cfg.d_model % cfg.num_heads:
            raise CheckpointError(f"checkpoint: d_model {cfg.d_model} not divisible by num_heads {cfg.num_heads}",
                                  source)
        want = expected_shapes_v2(cfg)
        missing, extra = sorted(set(want) - set(params)), sorted(set(params) - set(want))
        if missing or extra:
            raise CheckpointError(f"checkpoint: weights do not fit the config (missing {missing}, "
                                  f"unexpected {extra})", source)
        self.w: dict[str, np.ndarray] = {}
        for name, shape in want.items():
            arr = np.asarray(params[name])
            if arr.shape != shape:
                raise CheckpointError(f"checkpoint: {name}: expected shape {shape}, got {tuple(arr.shape)}", source)
            if not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)):
                raise CheckpointError(f"checkpoint: {name}: expected finite floats", source)
            # Linear weights stored transposed (in, out) for x @ W.
            a = np.ascontiguousarray(arr.T if arr.ndim == 2 else arr, dtype=np.float32)
            self.w[name] = a
        self.cfg = cfg
        d = cfg.d_model
        self._d, self._h = d, cfg.num_heads
        self._cache: dict[str, np.ndarray] | None = None
        w = self.w
        self._ctx_dec, self._ctx_glob = w["context.weight"][:d], w["context.weight"][d:]

    # -- the static encoder ---------------------------------------------------------
    def encode(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Encoded static tokens (B, 2 + M + N, d): global, retire, AGVs, tasks."""
        with one_blas_thread():
            return self._encode(obs)

    def _encode(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        w, d, H = self.w, self._d, self._h
        B = obs["agv_s"].shape[0]
        x = np.concatenate([
            (obs["glob_s"] @ w["glob_embed.weight"] + w["glob_embed.bias"])[:, None],
            np.broadcast_to(w["retire"], (B, 1, d)),
            obs["agv_s"] @ w["agv_embed.weight"] + w["agv_embed.bias"],
            obs["task_s"] @ w["task_embed.weight"] + w["task_embed.bias"]], axis=1).astype(np.float32)
        real = np.concatenate([np.ones((B, 2), dtype=bool), obs["agv_mask"].astype(bool),
                               obs["task_mask"].astype(bool)], axis=1)
        key_bias = np.where(real, np.float32(0.0), np.float32(-np.inf))[:, None, None, :]  # (B, 1, 1, T)
        T, hd = x.shape[1], d // H
        for i in range(self.cfg.num_layers):
            p = f"encoder.layers.{i}."
            y = _layer_norm(x, w[p + "norm1.weight"], w[p + "norm1.bias"])
            qkv = y @ w[p + "self_attn.in_proj_weight"] + w[p + "self_attn.in_proj_bias"]  # (B, T, 3d)
            q, k, v = (qkv[..., j * d:(j + 1) * d].reshape(B, T, H, hd).transpose(0, 2, 1, 3) for j in range(3))
            att = _softmax(q @ k.transpose(0, 1, 3, 2) / np.float32(math.sqrt(hd)) + key_bias)
            o = (att @ v).transpose(0, 2, 1, 3).reshape(B, T, d)
            x = x + (o @ w[p + "self_attn.out_proj.weight"] + w[p + "self_attn.out_proj.bias"])
            y = _layer_norm(x, w[p + "norm2.weight"], w[p + "norm2.bias"])
            hid = np.maximum(y @ w[p + "linear1.weight"] + w[p + "linear1.bias"], np.float32(0.0))
            x = x + (hid @ w[p + "linear2.weight"] + w[p + "linear2.bias"])
        return _layer_norm(x, w["norm.weight"], w["norm.bias"]).astype(np.float32)

    def encoded(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """:meth:`encode` through the per-row cache of :meth:`logits` (the rows whose static features changed
        are encoded again)."""
        with one_blas_thread():
            return self._encoded(obs)

    def _encoded(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """:meth:`encode`, reusing the cached rows whose static features did not change."""
        keys = f.STATIC_KEYS + ("agv_mask", "task_mask")
        c = self._cache
        if c is not None and all(c[k].shape == obs[k].shape for k in keys):
            same = np.ones(obs["agv_s"].shape[0], dtype=bool)
            for k in keys:
                same &= (c[k] == obs[k]).reshape(len(same), -1).all(axis=1)
            if same.all():
                return c["h"]
            new = np.flatnonzero(~same)
            h = c["h"].copy()
            h[new] = self._encode_unique({k: obs[k][new] for k in keys})
        else:
            h = self._encode_unique(obs)
        self._cache = {**{k: np.array(obs[k]) for k in keys}, "h": h}
        return h

    def _encode_unique(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """:meth:`_encode` of each distinct row once (multi-start rows share their augmentation's tokens)."""
        keys = f.STATIC_KEYS + ("agv_mask", "task_mask")
        B = obs["agv_s"].shape[0]
        if B == 1:
            return self._encode(obs)
        flat = np.concatenate([np.asarray(obs[k], dtype=np.float32).reshape(B, -1) for k in keys], axis=1)
        _, first, inverse = np.unique(flat, axis=0, return_index=True, return_inverse=True)
        if len(first) == B:
            return self._encode(obs)
        return self._encode({k: obs[k][first] for k in keys})[inverse.reshape(-1)]

    # -- the per-step head -------------------------------------------------------------
    def head(self, h: np.ndarray, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
        """Masked pointer logits (B, N + 1) from encoded tokens ``h`` and the dynamic features of ``obs``."""
        with one_blas_thread():
            return self._head(h, obs, mask)

    def _head(self, h: np.ndarray, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
        # Only the tasks some row may pick: a masked task is out of the glimpse (weight exactly 0)
        # and of the pointer (NEG), so dropping its column changes no output.
        w, d, H = self.w, self._d, self._h
        mask = np.asarray(mask, dtype=bool)
        B, N = mask.shape[0], mask.shape[1] - 1
        M = obs["agv_d"].shape[1]
        cols = np.flatnonzero(mask[:, :N].any(axis=0))
        C = len(cols)
        rows = np.arange(B)
        zero = np.float32(0.0)
        h_glob = h[:, 0] + (obs["glob_d"] @ w["glob_dyn.weight"] + w["glob_dyn.bias"])
        h_ret = h[:, 1]
        a_hid = np.maximum(obs["agv_d"] @ w["agv_dyn.0.weight"] + w["agv_dyn.0.bias"], zero)
        h_agv = h[:, 2:2 + M] + (a_hid @ w["agv_dyn.2.weight"] + w["agv_dyn.2.bias"])
        t_hid = np.maximum(obs["task_d"][:, cols] @ w["task_dyn.0.weight"] + w["task_dyn.0.bias"], zero)
        h_task = h[:, 2 + M + cols] + (t_hid @ w["task_dyn.2.weight"] + w["task_dyn.2.bias"])
        h_dec = h_agv[rows, np.asarray(obs["decider"], dtype=np.int64)]
        q0 = h_dec @ self._ctx_dec + h_glob @ self._ctx_glob + w["context.bias"]
        tokens = np.concatenate([h_task, h_agv, h_ret[:, None]], axis=1)  # (B, C + M + 1, d)
        seen = np.concatenate([mask[:, cols], np.asarray(obs["agv_mask"], dtype=bool), np.ones((B, 1), bool)], 1)
        kv = tokens @ w["glimpse_kv.weight"] + w["glimpse_kv.bias"]
        hd = d // H
        k = kv[..., :d].reshape(B, -1, H, hd).transpose(0, 2, 3, 1)  # (B, H, hd, T)
        v = kv[..., d:].reshape(B, -1, H, hd).transpose(0, 2, 1, 3)  # (B, H, T, hd)
        score = (q0.reshape(B, H, 1, hd) @ k)[:, :, 0] / np.float32(math.sqrt(hd))  # (B, H, T)
        score = np.where(seen[:, None, :], score, np.float32(-np.inf))
        att = _softmax(score)
        g = (att[:, :, None, :] @ v)[:, :, 0].reshape(B, d)
        q = q0 + (g @ w["glimpse_out.weight"] + w["glimpse_out.bias"])
        pk = tokens[:, np.r_[np.arange(C), C + M]] @ w["key.weight"] + w["key.bias"]  # (B, C + 1, d)
        score = (pk @ q[:, :, None])[:, :, 0] / np.float32(math.sqrt(d))
        out = np.full((B, N + 1), NEG, dtype=np.float32)
        out[:, cols] = np.float32(self.cfg.tanh_clip) * np.tanh(score[:, :C])
        out[:, N] = np.float32(self.cfg.tanh_clip) * np.tanh(score[:, C])
        return np.where(mask, out, NEG)

    def logits(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
        """Masked pointer logits (B, N + 1), float32 (the encoding cached per row, see the module docstring)."""
        with one_blas_thread():
            return self._head(self._encoded(obs), obs, mask)
