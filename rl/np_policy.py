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

Exactness: the same function up to float32 rounding
(``tests/rl/test_np_policy.py`` holds the logits equal to the torch ``Agent``
and greedy decoding to the same actions; ``python -m rl.bench_infer
--check-actions`` over the shipped suites). For speed, the last encoder layer
is evaluated only for the tokens the pointer head reads (the global, retire
and deciding-AGV tokens and the task tokens some row may pick), with keys and
values from every real token (served tasks are real tokens: ``task_mask``
masks padding only, so they cannot be dropped); padded tokens are dropped when
every row shares one padding pattern (a masked key contributes an exact 0);
each LayerNorm's affine and the attention scales are folded into the linear
map after them; the softmax is normalised after the value product and skips
the row maximum when every score is bounded by :data:`SAFE_EXP` (from the
weights alone, :func:`_score_bound`: 13.2 for the shipped model, or else from
the input's ``|q| |k|``).

:func:`load_policy` reads a checkpoint of :mod:`rl.checkpoint` with
``safetensors.numpy`` and its JSON config (never unpickled, never torch).

Threads: every forward runs its BLAS calls on one thread (numpy's OpenBLAS,
``openblas_set_num_threads_local``, restored afterwards, only for the calling
thread; :func:`hybrid_sched._platform.one_blas_thread`). On the shared 2-core
machine a two-thread BLAS call waits for both cores, which made one decision
of a 1000-task instance take 0.6 s instead of a few ms; the torch solver set
``torch.set_num_threads(1)`` for the same reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_sched._platform import one_blas_thread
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


SAFE_EXP = 60.0
"""Attention scores bounded by this in magnitude are exponentiated without subtracting the row
maximum (no float32 overflow or underflow of a row sum: ``exp(60) * tokens`` stays far below
float32 max and ``exp(-60)`` above its smallest normal); larger bounds subtract the maximum."""


@dataclass(frozen=True)
class _Layer:
    """One encoder layer with each LayerNorm's affine folded into the linear map after it."""

    w_q: np.ndarray  # (d, d): gamma1 * W_q^T / sqrt(head dim)
    b_q: np.ndarray
    w_kt: np.ndarray  # (d, d): (gamma1 * W_k^T)^T, so keys come out transposed (d, T)
    b_kt: np.ndarray  # (d, 1)
    w_v: np.ndarray  # (d, H * (hd + 1)): per head the values and a zero column whose bias is 1
    b_v: np.ndarray
    w_out: np.ndarray  # (d, d)
    b_out: np.ndarray
    w1: np.ndarray  # (d, f): gamma2 * W_1^T
    b1: np.ndarray
    w2: np.ndarray  # (f, d)
    b2: np.ndarray
    score_bound: float  # bounds every |q . k| of this layer, whatever the input (see _score_bound)


def _score_bound(w_q: np.ndarray, b_q: np.ndarray, w_k: np.ndarray, b_k: np.ndarray, heads: int) -> float:
    """A bound on every attention score ``|q . k|`` of a layer, from its weights alone.

    The normalised token ``y = (x - mean) / sqrt(var + eps)`` has ``|y| < sqrt(d)``, so a
    head's query has ``|q| <= ||W_q||_2 sqrt(d) + |b_q|`` (spectral norm), the same for
    keys, and ``|q . k| <= |q| |k|``. ``w_q``, ``w_k`` are (d_in, d_out), scale folded in.
    """
    d = w_q.shape[0]
    hd = w_q.shape[1] // heads
    out = 0.0
    for h in range(heads):
        cols = slice(h * hd, (h + 1) * hd)
        q = np.linalg.norm(w_q[:, cols], 2) * math.sqrt(d) + np.linalg.norm(b_q[cols])
        k = np.linalg.norm(w_k[:, cols], 2) * math.sqrt(d) + np.linalg.norm(b_k[cols])
        out = max(out, float(q * k))
    return out


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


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

    def __init__(self, params: dict[str, np.ndarray], cfg: PolicyConfig | None = None,
                 source: str | None = None) -> None:
        if cfg is None:
            cfg = PolicyConfig()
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
        d, H = cfg.d_model, cfg.num_heads
        hd = d // H
        self._d, self._h, self._hd = d, H, hd
        w = {k: v.astype(np.float64) for k, v in p.items()}  # folded in float64, stored as float32
        self._agv_w, self._agv_b = _f32(w["agv_embed.weight"].T), _f32(w["agv_embed.bias"])
        self._task_w, self._task_b = _f32(w["task_embed.weight"].T), _f32(w["task_embed.bias"])
        self._glob_w, self._glob_b = _f32(w["glob_embed.weight"].T), _f32(w["glob_embed.bias"])
        self._retire = _f32(w["retire"])
        self._avg = np.full((d, 1), 1.0 / d, dtype=np.float32)
        self._layers: list[_Layer] = []
        for i in range(cfg.num_layers):
            q = f"encoder.layers.{i}."
            w_in, b_in = w[q + "self_attn.in_proj_weight"], w[q + "self_attn.in_proj_bias"]
            g1, be1 = w[q + "norm1.weight"], w[q + "norm1.bias"]
            g2, be2 = w[q + "norm2.weight"], w[q + "norm2.bias"]
            wq, wk, wv = w_in[:d].T, w_in[d:2 * d].T, w_in[2 * d:].T  # (d_in, d_out)
            bq, bk, bv = b_in[:d], b_in[d:2 * d], b_in[2 * d:]
            scale = 1.0 / math.sqrt(hd)
            w_v = np.zeros((d, H, hd + 1))
            b_v = np.zeros((H, hd + 1))
            w_v[:, :, :hd] = (g1[:, None] * wv).reshape(d, H, hd)
            b_v[:, :hd] = (be1 @ wv + bv).reshape(H, hd)
            b_v[:, hd] = 1.0
            w1, l1b = w[q + "linear1.weight"].T, w[q + "linear1.bias"]
            bound = _score_bound(g1[:, None] * wq * scale, (be1 @ wq + bq) * scale, g1[:, None] * wk, be1 @ wk + bk, H)
            self._layers.append(_Layer(
                _f32(g1[:, None] * wq * scale), _f32((be1 @ wq + bq) * scale),
                _f32((g1[:, None] * wk).T), _f32((be1 @ wk + bk)[:, None]),
                _f32(w_v.reshape(d, H * (hd + 1))), _f32(b_v.reshape(-1)),
                _f32(w[q + "self_attn.out_proj.weight"].T), _f32(w[q + "self_attn.out_proj.bias"]),
                _f32(g2[:, None] * w1), _f32(be2 @ w1 + l1b),
                _f32(w[q + "linear2.weight"].T), _f32(w[q + "linear2.bias"]), bound))
        # The final LayerNorm folded into the pointer head; 1 / sqrt(d) into the query.
        g, be = w["norm.weight"], w["norm.bias"]
        wq, bq = w["query.weight"].T, w["query.bias"]  # (2d, d): decider rows, then global rows
        wk, bk = w["key.weight"].T, w["key.bias"]
        scale = 1.0 / math.sqrt(d)
        self._pq_dec = _f32(g[:, None] * wq[:d] * scale)
        self._pq_glob = _f32(g[:, None] * wq[d:] * scale)
        self._pq_b = _f32((be @ wq[:d] + be @ wq[d:] + bq) * scale)
        self._pk_w, self._pk_b = _f32(g[:, None] * wk), _f32(be @ wk + bk)

    # -- encoder ---------------------------------------------------------------------
    def _normalize(self, x: np.ndarray) -> np.ndarray:
        """LayerNorm without its affine (folded into the next linear map), eps 1e-5."""
        xc = x - x @ self._avg
        var = (xc * xc) @ self._avg
        var += np.float32(LAYER_NORM_EPS)
        return xc / np.sqrt(var)

    def _attend(self, lay: _Layer, x: np.ndarray, key_bias: np.ndarray | None,
                rows: np.ndarray | None) -> np.ndarray:
        """``x + SelfAttention(LayerNorm(x))`` for query tokens ``rows`` (all when None).

        ``key_bias`` (B, 1, 1, T) is 0 for real keys and -inf for padded ones
        (None: every key is real). The softmax is normalised after the value
        product (a column of ones among the values yields the row sums).
        """
        B, T, d = x.shape
        H, hd = self._h, self._hd
        y = self._normalize(x)
        kt = np.matmul(lay.w_kt, y.transpose(0, 2, 1))  # (B, d, T)
        kt += lay.b_kt
        kt = kt.reshape(B, H, hd, T)
        v1 = (y @ lay.w_v + lay.b_v).reshape(B, T, H, hd + 1).transpose(0, 2, 1, 3)  # (B, H, T, hd + 1)
        if rows is not None:
            x = x[:, rows]
            y = y[:, rows]
        Q = x.shape[1]
        q = (y @ lay.w_q + lay.b_q).reshape(B, Q, H, hd).transpose(0, 2, 1, 3)  # (B, H, Q, hd), pre-scaled
        s = q @ kt  # (B, H, Q, T)
        bound = lay.score_bound
        if not bound <= SAFE_EXP:  # the weights allow large scores: this input's |q| |k|
            bound = math.sqrt(float(np.einsum("bhqe,bhqe->bhq", q, q).max()) *
                              float(np.einsum("bhet,bhet->bht", kt, kt).max()))
        if key_bias is not None:
            s += key_bias
        if not bound <= SAFE_EXP:
            s -= s.max(axis=-1, keepdims=True)
        np.exp(s, out=s)
        o = s @ v1  # (B, H, Q, hd + 1): weighted values and the row sums
        o = (o[..., :hd] / o[..., hd:]).transpose(0, 2, 1, 3).reshape(B, Q, d)
        out = o @ lay.w_out
        out += lay.b_out
        out += x
        return out

    def _feed_forward(self, lay: _Layer, x: np.ndarray) -> np.ndarray:
        hdn = self._normalize(x) @ lay.w1
        hdn += lay.b1
        np.maximum(hdn, 0.0, out=hdn)
        out = hdn @ lay.w2
        out += lay.b2
        out += x
        return out

    def logits(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
        """Masked pointer logits (B, N + 1), retire last, as :meth:`rl.policy.Agent.logits` (float32).

        ``obs`` is the observation batch of :mod:`rl.env` (``agv`` (B, M, Fa),
        ``task`` (B, N, Ft), ``glob`` (B, G), ``agv_mask`` (B, M),
        ``task_mask`` (B, N), ``decider`` (B,)); ``mask`` (B, N + 1) is the
        action mask. Masked entries hold ``float32`` min.
        """
        with one_blas_thread():
            return self._logits(obs, mask)

    def _logits(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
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
        x = np.empty((B, 2 + M + N, self._d), dtype=np.float32)
        np.matmul(glob, self._glob_w, out=x[:, 0])
        x[:, 0] += self._glob_b
        x[:, 1] = self._retire
        np.matmul(agv, self._agv_w, out=x[:, 2:2 + M])
        x[:, 2:2 + M] += self._agv_b
        np.matmul(task, self._task_w, out=x[:, 2 + M:])
        x[:, 2 + M:] += self._task_b
        real = np.concatenate([np.ones((B, 2), dtype=bool), agv_real, task_real], axis=1)
        if B == 1 or (real == real[0]).all():  # one padding pattern: drop the padded tokens
            if not real[0].all():
                x = x[:, real[0]]
            pos = np.cumsum(real[0]) - 1  # token -> row of x
            key_bias = None
        else:
            pos = np.arange(real.shape[1])
            key_bias = np.where(real, np.float32(0.0), np.float32(-np.inf)).astype(np.float32)[:, None, None, :]

        # The last layer only for the tokens the pointer head reads: global, retire, the
        # decider (per row: a gather after the layer) and every task some row may pick.
        cols = np.flatnonzero(mask[:, :N].any(axis=0)) if B > 1 else np.flatnonzero(mask[0, :N])
        udec = np.unique(dec) if B > 1 else dec
        rows = pos[np.concatenate([[0, 1], 2 + udec, 2 + M + cols])]
        for lay in self._layers[:-1]:
            x = self._feed_forward(lay, self._attend(lay, x, key_bias, None))
        lay = self._layers[-1]
        h = self._normalize(self._feed_forward(lay, self._attend(lay, x, key_bias, rows)))  # (B, 2 + U + C, d)
        U = len(udec)
        h_dec = h[brow, 2 + np.searchsorted(udec, dec)] if B > 1 else h[:, 2]
        q = h_dec @ self._pq_dec + h[:, 0] @ self._pq_glob + self._pq_b  # (B, d), pre-scaled
        k = h[:, 2 + U:] @ self._pk_w + self._pk_b  # (B, C, d)
        k_ret = h[:, 1] @ self._pk_w + self._pk_b  # (B, d)
        score = np.empty((B, len(cols) + 1), dtype=np.float32)
        np.matmul(k, q[:, :, None], out=score[:, :-1, None])
        score[:, -1] = np.einsum("bd,bd->b", k_ret, q)
        np.tanh(score, out=score)
        score *= np.float32(self.cfg.tanh_clip)
        out = np.full((B, N + 1), NEG, dtype=np.float32)
        out[:, cols] = score[:, :-1]
        out[:, N] = score[:, -1]
        return np.where(mask, out, NEG)


def load_policy(stem: str | Path) -> tuple[NumpyAgent, EnvConfig]:
    """The numpy actor and environment config of a checkpoint (safetensors + JSON; never pickle, never torch).

    A ``features = "v2"`` or ``"v2r"`` checkpoint gives a :class:`rl.np_objective.NumpyObjectiveAgent`.

    Raises
    ------
    CheckpointError
        A missing / non-safetensors / non-JSON file, or weights that do not fit the config.
    InputError
        A config with an unknown key or a wrong type.
    """
    tensors, meta = load_checkpoint_arrays(stem)
    args = args_from_dict(meta.get("config", {}), str(stem))
    if args.features in ("v2", "v2r"):
        from rl.np_objective import NumpyObjectiveAgent

        return NumpyObjectiveAgent(model_state(tensors), args.policy_config(), source=str(stem)), args.env_config()
    agent = NumpyAgent(model_state(tensors), args.policy_config(), source=str(stem))
    return agent, args.env_config()
