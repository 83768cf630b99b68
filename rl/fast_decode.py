"""Fast decoding of the numpy objective-aware actor (``features = "v2"``): the same actions, without the env loop.

:func:`rl.decode.decode` steps a :class:`rl.env.DispatchVectorEnv` and asks the actor for logits over the whole
observation at each decision: the (AGVs x tasks) completion matrix, every dynamic feature, and the head over the
pending tasks. :func:`rollouts` builds the same batch (the same env ``reset``: instances, augmentations, AGV tie
orders), takes the first decision through the actor exactly as the env loop does (forced starts and the first
draw included), then runs its own loop that keeps the per-step state incrementally:

- the completion matrix ``comp[a, j]`` (AGV ``a`` takes task ``j`` next) changes only in the moved AGV's row;
  inactive AGVs' rows are ``inf`` in a copy that gives the best other AGV's completion;
- the AGV features that change only when an AGV moves (position, tasks, range, way back) are updated for the
  moved AGV alone; the decider's task features are computed for the pending tasks only;
- the head (:meth:`rl.np_objective.NumpyObjectiveAgent.head`) with its static parts computed once: the retire
  token's glimpse key / value and pointer key; the task tokens' glimpse key / value and pointer key in one
  product; the per-head glimpse scores as one product with a block-diagonal query.

Rows of one instance object (greedy, sampled, multi-start on augmentations: what ``rl`` and ``hybrid`` batch)
run in :class:`_Multi`, the same layout with a row axis; rows of several instances in :class:`_Loop`.
One greedy row (what ``hybrid`` and ``rl`` pay per greedy decode) runs in :class:`_Single`: the env's reset
state and the folded head are kept per instance object and actor between calls (no environment per call), its
first decision goes through the same fast head and guard as the others, and every per-task array is kept over the
pending tasks in slots, contiguous, so each decision is ~40 numpy calls on small arrays (their count, not their
arithmetic, is the cost at these sizes).

Every feature is computed from the quantities of :func:`rl.features.dynamic_features` in float64 (the float32
features are equal up to a last-bit rounding); the head's sums run in another order and its linear maps are
folded, which moves logits by float32 rounding (up to 3.4e-5 on 55 tuning instances). A decision whose two best
(for sampled rows: Gumbel-perturbed) logits lie closer than :data:`MARGIN` is recomputed by the actor's own head
on the features of :func:`rl.features.dynamic_features`, so a rounding difference never changes an action: for
one row the actions are those of the env loop.
(Within a batch the env loop's own logits depend on the batch's other rows by the same rounding, through the
columns they keep.) Sampling draws the env loop's uniforms (``default_rng(seed)``, one ``(rows, tasks + 1)``
draw per step).

The env loop stays the reference (``decode(..., fast=False)``) and the path for every other actor and every
:class:`rl.env.EnvConfig` field this module does not implement (:func:`applies`). Finished plans are scored by
:func:`hybrid_sched.evaluator.evaluate`.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time
import weakref
from collections.abc import Sequence

import numpy as np

from hybrid_sched._platform import one_blas_thread
from hybrid_sched.batch_eval import leg_completion
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate
from rl import features as f
from rl.env import DispatchVectorEnv, EnvConfig
from rl.np_policy import NEG

try:
    from numpy._core.umath import clip as _clip  # the ufunc itself: np.clip's wrapper costs ~2 us a call
except ImportError:  # numpy < 2
    _clip = np.clip

MARGIN = 1e-4
"""Two logits closer than this send the decision to the actor's own head (the fast head is within ~1e-6)."""

NEUTRAL_FIELDS = frozenset({"max_agvs", "max_tasks", "reward_mode", "reward_scale", "dynamic_penalty",
                            "invalid_action", "features", "hard_violation_cost", "collisions"})
"""``EnvConfig`` fields that do not change a decoding rollout's observations, masks or steps (rewards are off;
``collisions`` shapes the single env's reward only). Any other field set away from its default: the env loop."""


def applies(agent, cfg: EnvConfig) -> bool:
    """Whether :func:`rollouts` takes the env loop's actions for ``agent`` under ``cfg``."""
    from rl.np_objective import NumpyObjectiveAgent

    if not isinstance(agent, NumpyObjectiveAgent) or cfg.features not in f.VERSIONS:
        return False
    for fld in dataclasses.fields(cfg):
        if fld.name in NEUTRAL_FIELDS:
            continue
        if fld.default is not dataclasses.MISSING:
            default = fld.default
        elif fld.default_factory is not dataclasses.MISSING:
            default = fld.default_factory()
        else:
            return False
        if getattr(cfg, fld.name) != default:
            return False
    return True


def forced(logits: np.ndarray, mask: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The ``start[r]``-th best valid action of each row (the best when a row has fewer valid actions)."""
    order = np.argsort(-logits, axis=1, kind="stable")
    valid = mask.sum(axis=1)
    rank = np.where(start < valid, start, 0)
    return order[np.arange(len(order)), np.maximum(rank, 0)]


TANH_SLACK = 2e-5
"""How far ``clip * tanh`` in float64 may lie from the actor's float32 logits, twice (observed: ~1e-6)."""

SCORE_EPS = 1e-3
"""How far a fast pointer score may lie from the actor's (observed: ~1e-5) for :func:`on_plateau`."""


def on_plateau(logits: np.ndarray, raw: np.ndarray, best: float, clip: np.float32) -> bool:
    """Whether the near-best ``logits`` (``clip * tanh(raw)``, float32) stay the same numbers for every score
    within :data:`SCORE_EPS` of ``raw``. Near saturation float32 ``tanh`` is a step function, so tasks tie
    exactly at the top; when no near-best score lies near a step, the actor's own logits of those actions are
    the same numbers and the others stay below them, so the first of the tied actions is its argmax too."""
    near = logits >= best - MARGIN
    r, v = raw[near], logits[near]
    eps = np.float32(SCORE_EPS)
    return bool(np.array_equal(clip * np.tanh(r - eps), v) and np.array_equal(clip * np.tanh(r + eps), v))


def gumbel(logits: np.ndarray, mask: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Gumbel-perturbed logits of ``rl.decode``'s sampling (masked actions ``NEG``)."""
    return np.where(mask, logits - np.log(-np.log(u)), NEG)


class _Weights:
    """The head's weights folded once per actor (see :class:`_Single` for the layout of the tokens' rows).

    Task token ``j`` is ``hs_j + t2(t_hid_j) + bt2`` with ``t_hid_j = relu(t0(task_j) + bt0)``; every map after
    it is linear, so with ``y_j = [hs_j, 1, t_hid_j]`` its glimpse key, value and pointer key are each
    ``y_j @ (a (2d + 1, d) matrix)``. The same for the AGVs with ``y_a = [h_a, 1, 0, a_hid_a]`` (retire:
    ``[h_retire, 0, 1, 0]``, no MLP), whose context map gives the decider's part of the query; four more
    columns carry the global dynamic features in the decider's row (no key, value or pointer). One token
    matrix then holds both blocks of columns, so the glimpse scores are one product with the block-diagonal
    query, its values ``(attention @ y) @ (value and output maps, head by head)``.
    """

    def __init__(self, agent) -> None:
        w, d, H = agent.w, agent.cfg.d_model, agent.cfg.num_heads
        hd = d // H
        self.d, self.H, self.hd = d, H, hd
        self.w = w
        self.scale_hd = np.float32(math.sqrt(hd))
        self.scale_d = np.float32(math.sqrt(d))
        self.clip = np.float32(agent.cfg.tanh_clip)
        ctx_dec, ctx_glob = agent._ctx_dec, agent._ctx_glob
        self.ctx_glob = ctx_glob
        wk, wv = w["glimpse_kv.weight"][:, :d], w["glimpse_kv.weight"][:, d:]
        bk, bv = w["glimpse_kv.bias"][:d], w["glimpse_kv.bias"][d:]
        wkey, bkey = w["key.weight"], w["key.bias"]
        t2, bt2 = w["task_dyn.2.weight"], w["task_dyn.2.bias"]
        a2, ba2 = w["agv_dyn.2.weight"], w["agv_dyn.2.bias"]

        def fold_t(out, b_out):  # rows for y = [hs, 1, t_hid] of (hs + t2(t_hid) + bt2) @ out + b_out
            return np.vstack([out, (bt2 @ out + b_out)[None], t2 @ out])

        def fold_a(out, b_out):  # rows for y = [h, 1 (AGV), 1 (retire), a_hid]
            return np.vstack([out, (ba2 @ out + b_out)[None], b_out[None], a2 @ out])

        self.split = sp = 2 * d + 1  # task columns ..sp, AGV / retire columns sp..glob_col, then the global ones
        self.glob_col = sp + 2 * d + 2
        self.width = self.glob_col + f.GLOBAL_DYNAMIC
        no_glob = np.zeros((f.GLOBAL_DYNAMIC, d), dtype=np.float32)
        f32 = np.float32
        self.key_stack = np.vstack([fold_t(wk, bk), fold_a(wk, bk), no_glob]).astype(f32)  # (K, d)
        val = np.vstack([fold_t(wv, bv), fold_a(wv, bv), no_glob])
        go_w = w["glimpse_out.weight"] / self.scale_d
        self.val_out = np.concatenate([val[:, i * hd:(i + 1) * hd] @ go_w[i * hd:(i + 1) * hd]
                                       for i in range(H)]).astype(f32)  # (H K, d)
        ret_key = fold_a(wkey, bkey)
        ret_key[d] = 0.0  # an AGV's row has no pointer (only retire's)
        self.ptr = np.vstack([fold_t(wkey, bkey), ret_key, no_glob]).astype(f32)  # (K, d)
        # The glimpse's query q0 and q0 / sqrt(d) + the glimpse output's bias, from the decider's row at once.
        ctx = np.vstack([fold_a(ctx_dec, np.zeros(d, dtype=f32)), w["glob_dyn.weight"] @ ctx_glob])
        self.ctx = np.hstack([ctx, ctx / self.scale_d]).astype(f32)  # (2d + 6, 2d)
        self.go_b = w["glimpse_out.bias"] / self.scale_d
        hm = np.zeros((d, H), dtype=f32)
        for i in range(H):
            hm[i * hd:(i + 1) * hd, i] = 1.0
        self.head_q = hm / self.scale_hd  # (d, H): which head each query coordinate belongs to, scaled
        # First layers with the bias in a row: the tasks' feature 0 (served: 0 for a pending task) holds 1;
        # the AGVs' features get a column of ones.
        self.w0t = w["task_dyn.0.weight"].copy()
        self.w0t[0] = w["task_dyn.0.bias"]
        self.w0a = np.vstack([w["agv_dyn.0.weight"], w["agv_dyn.0.bias"][None]])
        self.w0tT = np.ascontiguousarray(self.w0t.T)  # (d, features)

    def single(self) -> _SingleWeights:
        """The single-row loop's fold of these weights (made once)."""
        got = self.__dict__.get("_single")
        if got is None:
            got = self._single = _SingleWeights(self)
        return got

    def q_static(self, h_glob: np.ndarray) -> np.ndarray:
        """The static part of ``[q0, q0 / sqrt(d) + glimpse output bias]`` from the encoded global token(s)."""
        w = self.w
        q = h_glob @ self.ctx_glob + w["glob_dyn.bias"] @ self.ctx_glob + w["context.bias"]
        return np.concatenate([q, q / self.scale_d + self.go_b], axis=-1).astype(np.float32)

    def tokens(self, h: np.ndarray, M: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The static parts of the token rows of encoded rows ``h`` (B, 2 + M + N, d): ``Y`` (B, M + 1 + n, K)
        with the AGVs' and retire's rows filled, and the tasks' ``[hs, 1]`` (B, n, d + 1)."""
        d, sp = self.d, self.split
        B = h.shape[0]
        Y = np.zeros((B, M + 1 + n, self.width), dtype=np.float32)
        Y[:, :M, sp:sp + d], Y[:, :M, sp + d] = h[:, 2:2 + M], 1.0
        Y[:, M, sp:sp + d], Y[:, M, sp + d + 1] = h[:, 1], 1.0
        hs1 = np.concatenate([h[:, 2 + M:2 + M + n], np.ones((B, n, 1), dtype=np.float32)], axis=2)
        return Y, hs1


def rollouts(agent, instances: Sequence[CompiledInstance], cfg: EnvConfig, inst_idx: np.ndarray,
             is_greedy: np.ndarray, start: np.ndarray, augment: np.ndarray | None, seed: int,
             deadline: float | None, verify: bool = False) -> tuple[list[tuple | None], dict]:
    """One batch of rollouts, row ``r`` on instance ``inst_idx[r]`` (``rl.decode``'s rows and arguments).

    Returns ``(results, stats)``: per row ``(routes, objective, violations)`` of its finished plan
    (:func:`hybrid_sched.evaluator.evaluate`) or None when the deadline came first; ``stats``: ``steps``,
    ``guarded`` (decisions sent to the actor's head by :data:`MARGIN`) and, with ``verify``, the actor's own
    logits computed at every decision too: ``max_abs_logit_diff`` over valid actions and ``raw_differing``
    (decisions whose fast choice, before the guard, differs from the actor's).
    """
    one = len(inst_idx) == 1 and bool(np.all(is_greedy))
    same = all(instances[int(i)] is instances[int(inst_idx[0])] for i in inst_idx)
    loop = _Single if one else (_Multi if same else _Loop)
    with one_blas_thread():
        return loop(agent, instances, cfg, inst_idx, is_greedy, start, augment, seed, deadline, verify).run()


DEAD = np.float32(-1e30)
"""A served slot's glimpse score in the single-row loop (finite: its weight times its values stays 0)."""


class _SingleWeights:
    """:class:`_Weights` folded once more for :class:`_Single`: the glimpse keys times each head's query folded
    into the context map (``G``: from the decider's token column to ``[pointer query part, keys times query]``),
    and one more task column, a served slot's mask (key 1 in every head, no value, no pointer)."""

    def __init__(self, W: _Weights) -> None:
        d, H, hd, sp, K = W.d, W.H, W.hd, W.split, W.width
        self.split = sp
        ctx = W.ctx.astype(float)  # (AGV columns, 2d): [q0, q0 / sqrt(d) + ...]
        self.keys = (W.key_stack.astype(float) / float(W.scale_hd)).reshape(K, H, hd)
        Ka = ctx.shape[0]
        gk = np.einsum("ahj,khj->ahk", ctx[:, :d].reshape(Ka, H, hd), self.keys)  # (Ka, H, K)
        self.G = self.with_dead(gk, 0.0).reshape(Ka, -1)
        self.ctx_q = ctx[:, d:]  # the query's context part (over sqrt(d))
        val = W.val_out.astype(float).reshape(H, K, d)
        self.val_out = self.with_dead(val.transpose(0, 2, 1), 0.0).transpose(0, 2, 1).reshape(H * (K + 1), d)
        self.ptr_t = np.vstack([W.ptr[:sp], np.zeros((1, d), dtype=np.float32)])  # the tasks' pointer rows

    def with_dead(self, a: np.ndarray, value: float) -> np.ndarray:
        """``a`` (..., K) with the mask column inserted after the tasks' columns."""
        sp = self.split
        return np.concatenate([a[..., :sp], np.full(a.shape[:-1] + (1,), value), a[..., sp:]], axis=-1)


_max_reduce, _min_reduce, _add_reduce = np.maximum.reduce, np.minimum.reduce, np.add.reduce
_WEIGHTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_STARTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _weights(agent) -> _Weights:
    """The actor's folded head, made once per actor object."""
    got = _WEIGHTS.get(agent)
    if got is None:
        got = _WEIGHTS[agent] = _Weights(agent)
    return got


def _start(ci: CompiledInstance, cfg: EnvConfig) -> tuple[dict, dict, dict, np.ndarray]:
    """``(st, dyn, obs, mask)`` of a one-row :class:`rl.env.DispatchVectorEnv` on ``ci`` after ``reset``
    (no augmentation), kept per instance object and config: the same arrays for every greedy decode of the
    instance (read, never written)."""
    per = _STARTS.get(ci)
    if per is None:
        per = _STARTS[ci] = {}
    got = per.get(cfg)
    if got is None:
        env = DispatchVectorEnv([ci], 1, config=cfg, rewards=False)
        obs, info = env.reset(seed=0, options={"instances": np.zeros(1, dtype=np.int64)})
        got = per[cfg] = (env.st, env.dyn, obs, info["action_mask"])
        for part in got[:3]:
            for v in part.values():
                v.setflags(write=False)
        got[3].setflags(write=False)
    return got


class _Loop:
    def __init__(self, agent, instances, cfg, inst_idx, is_greedy, start, augment, seed, deadline, verify):
        self.agent, self.instances, self.cfg = agent, list(instances), cfg
        self.deadline, self.verify = deadline, verify
        B = len(inst_idx)
        self.B, self.M, self.N = B, cfg.max_agvs, cfg.max_tasks
        self.env = DispatchVectorEnv(self.instances, B, config=cfg, rewards=False)
        options = {"instances": np.asarray(inst_idx, dtype=np.int64)}
        if augment is not None and np.any(augment):
            options["augment"] = np.asarray(augment, dtype=np.int64)
        self.obs0, info = self.env.reset(seed=seed, options=options)
        self.mask0 = info["action_mask"]
        self.is_greedy = np.asarray(is_greedy, dtype=bool)
        self.start = np.asarray(start, dtype=np.int64)
        self.rng = np.random.default_rng(seed)
        self.any_sampled = not self.is_greedy.all()
        self.W = _weights(agent)
        self.stats = {"steps": 0, "guarded": 0}
        if verify:
            self.stats.update({"max_abs_logit_diff": 0.0, "raw_differing": 0})

    # -- state ---------------------------------------------------------------------
    def _setup(self, h: np.ndarray) -> None:
        st, dyn, M, N, W = self.env.st, self.env.dyn, self.M, self.N, self.W
        B = self.B
        rows = np.arange(B)
        s: dict[str, np.ndarray] = {}
        s["ids"] = rows.copy()
        S = st["scale"].astype(float)
        s["Sc"] = S[:, None]
        s["Sv"] = S
        spd = st["speed"]
        s["spd"] = spd
        for k in ("release", "ps", "ds", "loaded", "maxd", "prio"):
            s[k] = st[k]
        s["agv_real"] = np.arange(M)[None, :] < st["m"][:, None]
        s["n"], s["m"] = st["n"], st["m"]
        self.ranged = self.cfg.features == "v2r" and bool(np.isfinite(st["maxd"]).any())  # the range slot
        due = st["due"]
        has_due = np.isfinite(due) & (st["dl_on"][:, None] > 0)
        s["has_due"] = has_due
        s["due0"] = np.where(has_due, due, 0.0)
        s["aw"] = st["alpha"][:, None] * st["weight"]
        s["kexp"] = st["k"][:, None]
        self.k_one = bool(np.all(st["k"] == 1.0))  # x ** 1 is x
        s["Sms"] = S * st["mean_speed"]
        s["rts"] = st["rts"]
        s["ntask_den"] = np.maximum(1.0, st["n"] / st["m"])
        s["loaded_t"] = st["loaded"][:, None, :] / spd[:, :, None]
        # Dynamic state (the env's, after reset).
        for k in ("t_free", "loc", "travelled", "ntask", "active", "served", "decider"):
            s[k] = dyn[k].copy()
        s["active"] &= s["agv_real"]
        L = st["dp"].shape[1]
        empty = np.take(st["dp"].reshape(B * L, N), (rows[:, None] * L + s["loc"]).ravel(), axis=0)
        s["E"] = empty.reshape(B, M, N) / spd[:, :, None]
        s["comp"] = (np.maximum(s["t_free"][:, :, None] + s["E"], st["release"][:, None, :]) + st["ps"][:, None, :]
                     + s["loaded_t"]) + st["ds"][:, None, :]
        s["comp_act"] = np.where(s["active"][:, :, None], s["comp"], np.inf)
        s["n_served"] = (dyn["served"] & (np.arange(N)[None, :] < st["n"][:, None])).sum(axis=1)
        s["n_active"] = s["active"].sum(axis=1)
        A = np.zeros((B, M, f.AGV_DYNAMIC))
        s["A"] = A
        self.s = s
        self._agv_moved(rows[:, None].repeat(M, 1).ravel(), np.tile(np.arange(M), B))
        # Encoded tokens and their static projections.
        Y, s["hs1"] = W.tokens(h, M, N)
        sp = W.split
        s["Ya"] = np.ascontiguousarray(Y[:, :M + 1, sp:])  # the AGVs' and retire's token rows (their columns)
        s["Yt"] = np.zeros((B, sp, N), dtype=np.float32)  # the tasks' [hs, 1, t_hid], transposed: task columns across
        s["q_static"] = W.q_static(h[:, 0])
        s["ret_ptr"] = s["Ya"][:, M] @ W.ptr[sp:]  # retire's pointer key
        self.tcols: np.ndarray | None = None
        s["greedy"] = self.is_greedy.copy()
        self.routes: list[list[list[int]]] = [[[] for _ in range(M)] for _ in range(B)]

    def _agv_moved(self, r: np.ndarray, a: np.ndarray) -> None:
        """AGV features 3-9 (``rl.features.dynamic_features``) of AGVs ``a`` of rows ``r``: they change only
        when the AGV moves."""
        s = self.s
        loc = s["loc"][r, a]
        g = s["ids"][r]  # the batch row (the env's static arrays are not compacted)
        tr, tf, spd = s["travelled"][r, a], s["t_free"][r, a], s["spd"][r, a]
        S, Sms, rts = s["Sv"][r], s["Sms"][r], s["rts"][r]
        maxd = s["maxd"][r, a]
        has_range = np.isfinite(maxd)
        real = s["agv_real"][r, a]
        A = s["A"]
        A[r, a, 3:5] = self.env.st["loc_xy"][g, loc] * real[:, None]
        A[r, a, 5] = s["ntask"][r, a] / s["ntask_den"][r] * real
        left = np.where(has_range, maxd - tr, 0.0) / Sms
        A[r, a, 6] = np.where(has_range, left, 0.0) * real
        back = self.env.st["dback"][g, loc, a] / spd
        A[r, a, 7] = back * rts / S * real
        A[r, a, 8] = tr / Sms * 0.1 * real
        A[r, a, 9] = (tf + back * rts) / S * 0.1 * real

    def _compact(self, keep: np.ndarray) -> None:
        self.s = {k: v[keep] for k, v in self.s.items()}

    # -- features and head -----------------------------------------------------------
    def _features(self, cols: np.ndarray):
        """The decider's float32 features (``rl.features.dynamic_features``): glob (L, 4), agv (L, M, 10),
        task (L, C, 10) over the task columns ``cols``."""
        s = self.s
        L = len(s["ids"])
        ar = np.arange(L)
        d = s["decider"]
        t_now = s["t_free"][ar, d]
        tn = t_now[:, None]
        Sc = s["Sc"]
        own = s["comp"][ar, d]  # (L, N)
        ca = s["comp_act"]
        ca[ar, d] = np.inf
        other = _min_reduce(ca, 1)[:, cols]
        ca[ar, d] = own
        own = own[:, cols]
        fin = np.isfinite(other)
        has_due = s["has_due"][:, cols]
        T = np.empty((f.TASK_DYNAMIC, L, len(cols)))
        T[0] = 1.0  # served: 0 for a pending task; here 1, the first layer's bias (_Weights.w0t)
        T[9] = 0.0
        T[1] = (s["release"][:, cols] - tn) / Sc
        T[2] = np.where(has_due, (s["due0"][:, cols] - tn) / Sc, 0.0)
        T[3] = (own - tn) / Sc
        q = np.where(has_due, np.maximum(0.0, own - s["due0"][:, cols]), 0.0) / Sc
        T[4] = q
        T[5] = s["aw"][:, cols] * (q if self.k_one else q ** s["kexp"])
        T[6] = s["E"][ar[:, None], d[:, None], cols] / Sc
        T[7] = np.where(fin, (other - tn) / Sc, f.CLIP)
        T[8] = np.where(fin, (other - own) / Sc, f.CLIP)
        if self.ranged:
            T[f.RANGE_SLOT] = self._range_price(cols)
        task = np.empty((L, f.TASK_DYNAMIC, len(cols)), dtype=np.float32)  # (L, features, C)
        _clip(T.transpose(1, 0, 2), -f.CLIP, f.CLIP, out=task)
        A = s["A"]
        A[..., 0] = 0.0
        A[ar, d, 0] = 1.0
        A[..., 1] = s["active"]
        A[..., 2] = (s["t_free"] - tn) / Sc
        agv = np.empty(A.shape, dtype=np.float32)
        _clip(A, -f.CLIP, f.CLIP, out=agv)
        finish = _max_reduce(np.where(s["agv_real"], s["t_free"], -np.inf), 1)
        Sv = s["Sv"]
        g = np.empty((L, f.GLOBAL_DYNAMIC))
        g[:, 0] = t_now / Sv * 0.1
        g[:, 1] = s["n_served"] / s["n"]
        g[:, 2] = s["n_active"] / s["m"]
        g[:, 3] = (finish - t_now) / Sv
        glob = np.empty((L, f.GLOBAL_DYNAMIC), dtype=np.float32)
        _clip(g, -f.CLIP, f.CLIP, out=glob)
        return glob, agv, task

    def _range_price(self, cols: np.ndarray) -> np.ndarray:
        """(L, C) ``rl.features.range_price`` of the live rows' deciders over the task columns ``cols``."""
        s, st, M = self.s, self.env.st, self.M
        L = len(s["ids"])
        ar = np.arange(L)
        d = s["decider"]
        maxd = s["maxd"][ar, d]
        has = np.isfinite(maxd)
        out = np.zeros((L, len(cols)))
        if has.any():
            r, dd, g = ar[has], d[has], s["ids"][has]
            loc = s["loc"][r, dd]
            rts = st["rts"][g]
            leg = st["dp"][g[:, None], loc[:, None], cols[None, :]] + st["loaded"][g[:, None], cols[None, :]]
            back_new = st["dback"][g[:, None], M + cols[None, :], dd[:, None]] * rts[:, None]
            back_now = st["dback"][g, loc, dd] * rts
            out[r] = f.price_range(s["travelled"][r, dd][:, None], leg, back_new, back_now[:, None],
                                   maxd[has][:, None], st["mu"][g, None], st["a"][g, None], st["scale"][g, None])
        return out

    def _head(self, cols: np.ndarray, pending: np.ndarray, can_retire: np.ndarray) -> np.ndarray:
        """Masked logits (L, N + 1) of the live rows (the actor's head, folded as in :class:`_Weights`)."""
        s, W = self.s, self.W
        d, sp, M = W.d, W.split, self.M
        L = len(s["ids"])
        ar = np.arange(L)
        dec = s["decider"]
        glob, agv, task = self._features(cols)
        C = len(cols)
        Yt = s["Yt"][:, :, :C]  # the task columns' static parts are those of ``cols`` (_decide)
        hid = Yt[:, d + 1:sp]
        np.matmul(W.w0tT, task, out=hid)
        _clip(hid, 0.0, np.inf, out=hid)  # relu
        w, Ya, g = W.w, s["Ya"], W.glob_col - sp
        a_pre = agv.reshape(L * M, -1) @ w["agv_dyn.0.weight"] + w["agv_dyn.0.bias"]
        np.maximum(a_pre.reshape(L, M, d), 0.0, out=Ya[:, :M, d + 2:g])
        Ya[:, :M, g:] = 0.0
        Ya[ar, dec, g:] = glob
        q = Ya[ar, dec] @ W.ctx + s["q_static"]  # (L, 2d)
        kq = (W.key_stack @ (q[:, :d, None] * W.head_q)).transpose(0, 2, 1)  # (L, H, K)
        att = np.empty((L, W.H, M + 1 + C), dtype=np.float32)  # AGVs, retire, tasks; each block its columns
        np.matmul(kq[:, :, sp:], Ya.transpose(0, 2, 1), out=att[:, :, :M + 1])
        np.matmul(kq[:, :, :sp], Yt, out=att[:, :, M + 1:])
        seen = np.concatenate([s["agv_real"], np.ones((L, 1), dtype=bool), pending], axis=1)
        if not seen.all():
            np.copyto(att, np.float32(-np.inf), where=~seen[:, None, :])
        att -= att.max(axis=2, keepdims=True)
        np.exp(att, out=att)
        att /= att.sum(axis=2, keepdims=True)
        gy = np.empty((L, W.H, W.width), dtype=np.float32)
        np.matmul(att[:, :, M + 1:], Yt.transpose(0, 2, 1), out=gy[:, :, :sp])
        np.matmul(att[:, :, :M + 1], Ya, out=gy[:, :, sp:])
        qs = gy.reshape(L, -1) @ W.val_out + q[:, d:]  # (L, d): the pointer's query over sqrt(d)
        kp = qs @ W.ptr[:sp].T  # (L, 2d + 1)
        raw = np.zeros((L, self.N + 1), dtype=np.float32)  # the scores before tanh (for on_plateau)
        raw[:, cols] = np.matmul(kp[:, None, :], Yt)[:, 0]
        raw[:, self.N] = (s["ret_ptr"] * qs).sum(axis=1)
        self.raw = raw
        mask = np.zeros((L, self.N + 1), dtype=bool)
        mask[:, cols] = pending
        mask[:, self.N] = can_retire
        return np.where(mask, W.clip * np.tanh(raw), NEG)

    def _reference(self, sel: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The actor's own logits for live rows ``sel`` (features of ``rl.features.dynamic_features``)."""
        s, env = self.s, self.env
        ids = s["ids"][sel]
        st = {k: v[ids] for k, v in env.st.items()}
        dyn = {k: s[k][sel] for k in ("t_free", "loc", "travelled", "ntask", "active", "served", "decider")}
        obs = f.dynamic_features(st, dyn, self.cfg.features)
        obs["agv_mask"] = s["agv_real"][sel].astype(np.int8)
        obs["decider"] = dyn["decider"]
        return self.agent.head(self.h[ids], obs, mask)

    # -- the loop ----------------------------------------------------------------------
    def _draw(self) -> np.ndarray | None:
        if not self.any_sampled:
            return None
        u = self.rng.random((self.B, self.N + 1), dtype=np.float32)
        return np.maximum(u, np.float32(1e-20))

    def _first_decision(self) -> np.ndarray:
        """The first decision of every row exactly as rl.decode's env loop takes it (forced starts need the whole
        order); encodes the rows (``self.h``) and sets up the loop's state."""
        agent = self.agent
        self.h = agent.encoded(self.obs0)
        logits = agent.head(self.h, self.obs0, self.mask0)
        act = logits.argmax(axis=-1)
        u = self._draw()
        if u is not None:
            act = np.where(self.is_greedy, act, gumbel(logits, self.mask0, u).argmax(axis=-1))
        if (self.start >= 0).any():
            act = np.where(self.start >= 0, forced(logits, self.mask0, self.start), act)
        self._setup(self.h)
        return act

    def run(self) -> tuple[list[tuple | None], dict]:
        B = self.B
        if self.deadline is not None and time.monotonic() > self.deadline:
            return [None] * B, self.stats
        act = self._first_decision()
        results: list[tuple | None] = [None] * B
        while True:
            self.stats["steps"] += 1
            finished = self._step(act)
            for r in finished:
                ci = self.instances[int(self.env.slot_instance[r])]
                routes = tuple(tuple(x) for x in self.routes[r][:ci.num_agvs])
                ev = evaluate(ci, routes)
                results[r] = (routes, float(ev.objective), len(ev.violations))
            if finished:
                keep = np.flatnonzero([results[r] is None for r in self.s["ids"].tolist()])
                if len(keep) == 0:
                    break
                self._compact(keep)
            if self.deadline is not None and time.monotonic() > self.deadline:
                break
            act = self._decide()
        return results, self.stats

    def _decide(self) -> np.ndarray:
        s = self.s
        served = s["served"]
        pending_all = ~served & (np.arange(self.N)[None, :] < s["n"][:, None])
        need = np.flatnonzero(pending_all.any(axis=0))
        cols = self.tcols
        if cols is None or len(cols) > len(need) * 5 // 4 + 8:
            # The task columns kept in the token rows: a superset of the pending ones (served ones masked),
            # renewed when a fifth of them is served, so their static parts are copied seldom.
            cols = self.tcols = need
            d = self.W.d
            s["Yt"][:, :d + 1, :len(cols)] = s["hs1"][:, cols].transpose(0, 2, 1)
        pending = pending_all[:, cols]
        can_retire = s["n_active"] > 1
        logits = self._head(cols, pending, can_retire)
        u = self._draw()
        greedy = s["greedy"]
        if u is not None:
            u = u[s["ids"]]
            mask = np.concatenate([pending_all, can_retire[:, None]], axis=1)
            val = np.where(greedy[:, None], logits, gumbel(logits, mask, u))
        else:
            mask = None
            val = logits
        act = val.argmax(axis=-1)
        top = np.partition(val, -2, axis=1)[:, -2:]
        close = np.flatnonzero(top[:, 1] - top[:, 0] < MARGIN)
        if self.verify:
            if mask is None:
                mask = np.concatenate([pending_all, can_retire[:, None]], axis=1)
            ref = self._reference(np.arange(len(act)), mask)
            self.stats["max_abs_logit_diff"] = max(self.stats["max_abs_logit_diff"],
                                                   float(np.abs(ref[mask] - logits[mask]).max()))
            rval = ref if u is None else np.where(greedy[:, None], ref, gumbel(ref, mask, u))
            self.stats["raw_differing"] += int((rval.argmax(axis=-1) != act).sum())
        if len(close):  # greedy rows whose near-best actions tie on a tanh plateau need no guard
            plateau = [r for r in close.tolist() if greedy[r] and on_plateau(logits[r], self.raw[r],
                                                                              float(logits[r].max()), self.W.clip)]
            close = np.setdiff1d(close, plateau)
        if len(close):
            self.stats["guarded"] += len(close)
            if mask is None:
                mask = np.concatenate([pending_all, can_retire[:, None]], axis=1)
            ref = self._reference(close, mask[close])
            if u is not None:
                ref = np.where(greedy[close, None], ref, gumbel(ref, mask[close], u[close]))
            act[close] = ref.argmax(axis=-1)
        return act

    def _step(self, act: np.ndarray) -> list[int]:
        """Apply the live rows' actions (``serve_slots``' recurrence), update the state; the rows that finished."""
        s, M, N = self.s, self.M, self.N
        L = len(s["ids"])
        ar = np.arange(L)
        a = s["decider"]
        retire = act == N
        take = ~retire
        if take.any():
            tr, ta, tj = ar[take], a[take], act[take]
            loc = s["loc"][tr, ta]
            comp = s["comp"][tr, ta, tj]
            dp = self.env.st["dp"]
            g = s["ids"][tr]
            leg = dp[g, loc, tj] + s["loaded"][tr, tj]
            s["t_free"][tr, ta] = comp
            s["loc"][tr, ta] = M + tj
            s["travelled"][tr, ta] += leg
            s["ntask"][tr, ta] += 1
            s["served"][tr, tj] = True
            s["n_served"][tr] += 1
            e = dp[g, M + tj] / s["spd"][tr, ta][:, None]
            s["E"][tr, ta] = e
            row = (np.maximum(comp[:, None] + e, s["release"][tr]) + s["ps"][tr] + s["loaded_t"][tr, ta]) \
                + s["ds"][tr]
            s["comp"][tr, ta] = row
            s["comp_act"][tr, ta] = row
            self._agv_moved(tr, ta)
            ids = s["ids"]
            for r, ag, jj in zip(ids[tr].tolist(), ta.tolist(), tj.tolist()):
                self.routes[r][ag].append(jj)
        if retire.any():
            rr, ra = ar[retire], a[retire]
            s["active"][rr, ra] = False
            s["n_active"][rr] -= 1
            s["comp_act"][rr, ra] = np.inf
        done = s["n_served"] == s["n"]
        # The next decider: the active AGV free first, ties by the slot's priority (rl.env.next_decider).
        t = np.where(s["active"], s["t_free"], np.inf)
        tie = t == t.min(axis=1, keepdims=True)
        s["decider"] = np.argmin(np.where(tie, s["prio"], np.inf), axis=1)
        return s["ids"][done].tolist()


class _Single(_Loop):
    """One greedy row: the state in Python scalars, the per-task arrays over the pending tasks only, in *slot*
    order (a served task's slot takes the last pending task's column, so nothing is gathered per decision),
    the tasks' token columns transposed (one row per coordinate, one column per slot), the head's linear maps
    folded where they meet (``h_task = h_static + mlp(task_d)``: the static part's glimpse key / value and
    pointer key are computed once, the dynamic part's through the product of the two maps). Exact ties are
    broken by task index, as the actor's argmax breaks them."""

    # Rows of the task features as this loop keeps them: the four "minus now" ones first (one subtraction).
    FEATURE_ORDER = (0, 1, 2, 3, 7, 4, 5, 6, 8, 9)

    def __init__(self, agent, instances, cfg, inst_idx, is_greedy, start, augment, seed, deadline, verify):
        self.agent, self.cfg = agent, cfg
        self.ci = instances[int(inst_idx[0])]
        self.deadline, self.verify = deadline, verify
        self.M, self.N = cfg.max_agvs, cfg.max_tasks
        self.st, self.dyn_start, self.obs0, self.mask0 = _start(self.ci, cfg)
        self.W = _weights(agent)
        self.stats = {"steps": 0, "guarded": 0}
        if verify:
            self.stats.update({"max_abs_logit_diff": 0.0, "raw_differing": 0})

    def _setup(self, h: np.ndarray) -> None:
        st, dyn, W, M = self.st, self.dyn_start, self.W, self.M
        m, n = int(st["m"][0]), int(st["n"][0])
        self.m, self.n = m, n
        S = float(st["scale"][0])
        self.S, self.invS = S, 1.0 / S
        spd = st["speed"][0, :m]
        self.spd = spd.tolist()
        self.dp = st["dp"][0]
        self.dback = st["dback"][0, :, :m].tolist()
        self.loc_xy = st["loc_xy"][0].tolist()
        self.release = st["release"][0, :n].tolist()
        self.ps, self.ds = st["ps"][0, :n].tolist(), st["ds"][0, :n].tolist()
        self.loaded = st["loaded"][0, :n].tolist()
        self.maxd = st["maxd"][0, :m].tolist()
        self.prio = st["prio"][0, :m].tolist()
        self.ranged = self.cfg.features == "v2r" and bool(np.isfinite(st["maxd"]).any())  # the range slot
        self.Sms = S * float(st["mean_speed"][0])
        self.rts = float(st["rts"][0])
        self.ntask_den = max(1.0, n / m)
        self.k = float(st["k"][0])
        # Dynamic state (the env's after reset), in Python lists; the env-format arrays are rebuilt for the
        # guard's reference head (_dyn).
        self.dyn0 = {k: dyn[k].copy() for k in ("t_free", "loc", "travelled", "ntask", "active", "served",
                                                 "decider")}
        self.dyn0["active"] &= np.arange(M)[None, :] < m
        self.t_free = self.dyn0["t_free"][0, :m].tolist()
        self.t_max = max(self.t_free)
        self.locs = self.dyn0["loc"][0, :m].tolist()
        self.travelled = self.dyn0["travelled"][0, :m].tolist()
        self.ntask = self.dyn0["ntask"][0, :m].tolist()
        self.active = self.dyn0["active"][0, :m].tolist()
        self.served = self.dyn0["served"][0, :n].tolist()
        self.n_active = sum(self.active)
        self.n_served = sum(self.served)
        self.decider = int(self.dyn0["decider"][0])
        # The next decider is the top of a heap of (free time, priority, AGV) over the active AGVs: the
        # active AGV free first, ties by the slot's priority (rl.env.next_decider).
        self.heap = [(self.t_free[a], self.prio[a], a) for a in range(m) if self.active[a]]
        heapq.heapify(self.heap)
        # Slots: the pending tasks; tid[s] is slot s's task, pos[j] task j's slot.
        tid = np.flatnonzero(~self.dyn0["served"][0, :n])
        self.tid = tid.tolist()
        self.pos = [0] * n
        for s_, j in enumerate(self.tid):
            self.pos[j] = s_
        self.C = len(tid)
        # One float64 array (rows x slots) holds every per-task row, so a served task's column moves in one
        # copy: completion if AGV a takes the task next (units of S; inf for an inactive AGV), a's empty leg
        # (units of S), a's services and loaded leg (units of S); release, due (0 without one), the decider's
        # completion and the best other AGV's (both written per decision); has due, due (inf without one),
        # alpha * weight. The distances from each delivery to the pickups: slots down (a row moves).
        self.r_es, self.r_pld, self.r_rel = m, 2 * m, 3 * m
        self.r_due, self.r_own, self.r_oth = 3 * m + 1, 3 * m + 2, 3 * m + 3
        self.r_hd, self.r_due_inf, self.r_aw = 3 * m + 4, 3 * m + 5, 3 * m + 6
        T = np.zeros((3 * m + 7, n))
        dpl = st["dp"][0]
        self.DT = np.ascontiguousarray(dpl[M:M + n, :n][:, tid].T)  # (slots, deliveries)
        due = st["due"][0, :n]
        has_due = np.isfinite(due) & (st["dl_on"][0] > 0)
        T[self.r_rel] = st["release"][0, :n] / S
        T[self.r_due] = np.where(has_due, due, 0.0) / S
        T[self.r_hd] = has_due
        T[self.r_due_inf] = np.where(has_due, T[self.r_due], np.inf)
        T[self.r_aw] = st["alpha"][0] * st["weight"][0, :n]
        T[self.r_pld:self.r_pld + m] = (st["ps"][0, :n][None, :] + st["loaded"][0, :n][None, :] / spd[:, None]
                                        + st["ds"][0, :n][None, :]) / S
        self.tS = np.array(self.t_free) / S
        T[m:2 * m] = dpl[np.array(self.locs)][:, :n] / spd[:, None] / S
        T[:m] = np.maximum(self.tS[:, None] + T[m:2 * m], T[self.r_rel]) + T[2 * m:3 * m]
        T[:m][~np.array(self.active, dtype=bool)] = np.inf
        self.T = T[:, tid] if len(tid) < n else T
        self.inv_spd_S = [1.0 / (v * S) for v in self.spd]
        # Task features (rows, FEATURE_ORDER) over the slots, row 0 (served: 0 for every pending task) holding 1
        # for the first layer's bias; AGV features in float32, clipped when written, a last column of ones.
        self.F = np.zeros((f.TASK_DYNAMIC, n))
        self.F[0] = 1.0
        self.Xf = np.zeros((f.TASK_DYNAMIC, n), dtype=np.float32)
        self.w0 = np.ascontiguousarray(W.w0t[list(self.FEATURE_ORDER)].T)  # (d, features)
        # One more row (retire's: all zero, so its MLP part stays 0).
        self.A = np.zeros((f.AGV_DYNAMIC + 1, m + 1), dtype=np.float32)  # transposed: one column per AGV
        self.A[-1, :m] = 1.0
        for a in range(m):
            self._agv(a)
        self.A[1, :m] = self.active
        self.a2 = self.A[2, :m]
        self.flag = 0
        # The head, folded (_Weights): the tokens' columns of the token matrix, transposed (one row per
        # coordinate): the AGVs' and retire's (``Ya``), the tasks' ``[hs, 1, t_hid]`` (``Yt``, slots across).
        Y, hs1 = W.tokens(h, M, n)
        d, sp = W.d, W.split
        self.Ya = np.ascontiguousarray(np.concatenate([Y[0, :m], Y[0, M:M + 1]])[:, sp:].T)
        self.a_hid = self.Ya[d + 2:2 * d + 2]
        self.glob = W.glob_col - sp
        # The tasks' columns, one more row: 0 for a pending slot, DEAD for a served one (its glimpse key).
        self.Yt = np.zeros((sp + 1, n), dtype=np.float32)
        self.Yt[:d + 1, :self.C] = hs1[0][tid].T
        self.Yt[sp, self.C:] = DEAD
        SW = self.SW = W.single()
        q_static = W.q_static(h[0, 0]).astype(float)
        # The pointer keys: the tasks' rows (one more: the mask row, none) and retire's.
        ret_ptr = self.Ya[:, m].astype(float) @ W.ptr[sp:].astype(float)
        keys = np.vstack([SW.ptr_t.astype(float), ret_ptr[None]])  # (sp + 2, d)
        # [the glimpse keys times each head's query, the pointer keys times the query's context part]
        # = (the decider's column) @ G + qk_static; the pointer keys times the query's glimpse part: P @ gy.
        kq_static = np.einsum("hj,khj->hk", q_static[:d].reshape(W.H, W.hd), SW.keys)
        self.qk_static = np.concatenate([SW.with_dead(kq_static, 1.0).ravel(), keys @ q_static[d:]]).astype(np.float32)
        self.G = np.concatenate([SW.G, SW.ctx_q @ keys.T], axis=1).astype(np.float32)
        self.P = (keys @ SW.val_out.T).astype(np.float32)  # (sp + 2, H (K + 1))
        self.qk = np.zeros(len(self.qk_static), dtype=np.float32)
        nk = W.H * (W.width + 1)
        kq = self.qk[:nk].reshape(W.H, W.width + 1)
        self.kq_t, self.kq_a, self.kp_q = kq[:, :sp + 1], kq[:, sp + 1:], self.qk[nk:]
        self.kp = np.zeros(sp + 2, dtype=np.float32)
        self.kp_t = self.kp[:sp + 1]
        self.h_buf = np.zeros((W.H, 1), dtype=np.float32)
        self.gy = np.zeros((W.H, W.width + 1), dtype=np.float32)
        self.gy_t, self.gy_a, self.gy_flat = self.gy[:, :sp + 1], self.gy[:, sp + 1:], self.gy.reshape(-1)
        self.routes = [[[] for _ in range(M)]]
        self.all_due = bool(has_due.all())
        self.any_due = bool(has_due.any())
        self._layout(self.C)

    def _agv(self, a: int) -> None:
        """AGV features 3-9 of AGV ``a`` (``rl.features.dynamic_features``): they change only when it moves."""
        loc, tr, tf, S = self.locs[a], self.travelled[a], self.t_free[a], self.S
        maxd = self.maxd[a]
        back = self.dback[loc][a] / self.spd[a]
        x, y = self.loc_xy[loc]  # in [0, 1]
        c = f.CLIP
        left = (maxd - tr) / self.Sms if math.isfinite(maxd) else 0.0
        left = -c if left < -c else (c if left > c else left)
        k = self.ntask[a] / self.ntask_den  # the others >= 0 but the last (a negative availability)
        b = back * self.rts / S
        t = tr / self.Sms * 0.1
        fin = (tf + back * self.rts) / S * 0.1
        fin = -c if fin < -c else (c if fin > c else fin)
        self.A[3:-1, a] = (x, y, k if k < c else c, left, b if b < c else c, t if t < c else c, fin)

    def _layout(self, width: int) -> None:
        """The per-slot arrays cut to their first ``width`` slots (contiguous: numpy's calls on them are the
        fast ones) and their views; slots from ``self.C`` on hold served tasks, out of the glimpse."""
        W, m, d = self.W, self.m, self.W.d
        self.width = width
        T = self.T = np.ascontiguousarray(self.T[:, :width])
        F = self.F = np.ascontiguousarray(self.F[:, :width])
        self.Xf = np.zeros((f.TASK_DYNAMIC, width), dtype=np.float32)
        Yt = self.Yt = np.ascontiguousarray(self.Yt[:, :width])
        self.YtT, self.t_hid = Yt.T, Yt[d + 1:W.split]
        self.att = np.zeros((W.H, m + 1 + width), dtype=np.float32)
        self.att_a, self.att_t = self.att[:, :m + 1], self.att[:, m + 1:]
        self.raw_buf = np.zeros(width + 1, dtype=np.float32)
        self.raw_t = self.raw_buf[1:]
        self.v_own, self.v_oth, self.v_comp = T[self.r_own], T[self.r_oth], T[:m]
        self.v_g4, self.v_hd, self.v_dinf = T[self.r_rel:self.r_oth + 1], T[self.r_hd], T[self.r_due_inf]
        self.v_aw, self.v_rel = T[self.r_aw], T[self.r_rel]
        self.x14, self.x2, self.x5, self.x6, self.x7, self.x8 = F[1:5], F[2], F[5], F[6], F[7], F[8]

    def _scores(self) -> np.ndarray:
        """The pointer's scores before tanh ``[retire, slot 0, slot 1, ...]`` (float32; also ``self.raw``)."""
        W, T = self.W, self.T
        dec = self.decider
        t_now = self.t_free[dec]
        tnS = t_now * self.invS
        # The decider's completions, then its row out of the others' minimum (it is written again when it acts).
        own, row = self.v_own, T[dec]
        np.copyto(own, row)
        row.fill(np.inf)
        other = np.minimum.reduce(self.v_comp, 0, None, self.v_oth)  # inf: no other active AGV
        np.subtract(self.v_g4, tnS, self.x14)  # release, due, own, other - now
        if not self.all_due:
            np.multiply(self.x2, self.v_hd, self.x2)
        if self.any_due:
            x5 = self.x5
            np.subtract(own, self.v_dinf, x5)  # -inf without a due time
            np.maximum(x5, 0.0, out=x5)
            if self.k == 1.0:
                np.multiply(x5, self.v_aw, self.x6)
            else:
                np.power(x5, self.k, self.x6)
                np.multiply(self.x6, self.v_aw, self.x6)
        np.copyto(self.x7, T[self.r_es + dec])
        np.subtract(other, own, self.x8)  # inf (no other active AGV) clips to CLIP, as the reference's
        if self.ranged:
            self._range_slot(dec)
        Xf, hid = self.Xf, self.t_hid
        _clip(self.F, -f.CLIP, f.CLIP, Xf)
        np.matmul(self.w0, Xf, hid)
        _clip(hid, 0.0, np.inf, hid)  # relu
        A, a2, Ya = self.A, self.a2, self.Ya
        A[0, self.flag] = 0.0
        A[0, dec] = 1.0
        np.subtract(self.tS, tnS, a2)
        _clip(a2, -f.CLIP, f.CLIP, a2)
        ahid = self.a_hid
        np.matmul(W.w0a.T, A, ahid)
        _clip(ahid, 0.0, np.inf, ahid)
        c, S, m, g = f.CLIP, self.S, self.m, self.glob
        # The global features in the decider's column only (no key, value or pointer reads them: the other
        # columns may keep old ones).
        t = t_now / S * 0.1
        u = (self.t_max - t_now) / S  # >= 0
        Ya[g:, dec] = (-c if t < -c else (c if t > c else t), self.n_served / self.n, self.n_active / m,
                       u if u < c else c)
        self.flag = dec
        qk = self.qk
        np.matmul(Ya[:, dec], self.G, qk)
        np.add(qk, self.qk_static, qk)
        att, att_t = self.att, self.att_t
        np.matmul(self.kq_a, Ya, self.att_a)
        np.matmul(self.kq_t, self.Yt, att_t)  # a served slot's score: DEAD
        hb = self.h_buf
        _max_reduce(att, 1, None, hb, True)
        np.subtract(att, hb, att)
        np.exp(att, att)
        _add_reduce(att, 1, None, hb, True)
        np.divide(att, hb, att)
        np.matmul(att_t, self.YtT, self.gy_t)
        np.matmul(self.att_a, Ya.T, self.gy_a)
        # The pointer keys' products with the query (the tasks' rows, then retire's), its glimpse part and its
        # context part (in qk) apart.
        kp = self.kp
        np.matmul(self.P, self.gy_flat, kp)
        np.add(kp, self.kp_q, kp)
        raw = self.raw = self.raw_buf[:self.C + 1]
        raw[0] = kp[-1]
        np.matmul(self.kp_t, self.Yt, self.raw_t)
        return raw

    def _range_slot(self, dec: int) -> None:
        """The range slot of the task features (``rl.features.range_price``) over the pending slots."""
        x = self.F[f.RANGE_SLOT]
        x.fill(0.0)
        maxd = self.maxd[dec]
        if not math.isfinite(maxd) or not self.C:
            return
        st = self.st
        tid = np.array(self.tid)
        loc, rts = self.locs[dec], self.rts
        leg = st["dp"][0, loc, tid] + st["loaded"][0, tid]
        back_new = st["dback"][0, self.M + tid, dec] * rts
        back_now = st["dback"][0, loc, dec] * rts
        x[:self.C] = f.price_range(self.travelled[dec], leg, back_new, back_now, maxd, st["mu"][0], st["a"][0],
                                   st["scale"][0])

    def _logits(self) -> np.ndarray:
        """The logits ``[retire, slot 0, slot 1, ...]`` (float32, the actor's ``clip * tanh``) of :meth:`_scores`."""
        out = np.tanh(self._scores())
        out *= self.W.clip
        return out

    def _exact_tie(self, lt: np.ndarray, best: float) -> bool:
        """:func:`on_plateau` over the near-best tasks and, when it may retire, retire (``lt``: retire first)."""
        if self.n_active > 1 and lt[0] >= best - MARGIN:
            return on_plateau(lt, self.raw, best, self.W.clip)
        return on_plateau(lt[1:], self.raw[1:], best, self.W.clip)

    def _dyn(self) -> dict[str, np.ndarray]:
        """The env-format dynamic state (for the actor's own head)."""
        m, n = self.m, self.n
        dyn = {k: v.copy() for k, v in self.dyn0.items()}
        dyn["t_free"][0, :m] = self.t_free
        dyn["loc"][0, :m] = self.locs
        dyn["travelled"][0, :m] = self.travelled
        dyn["ntask"][0, :m] = self.ntask
        dyn["active"][0, :m] = self.active
        dyn["served"][0, :n] = self.served
        dyn["decider"][0] = self.decider
        return dyn

    def _reference(self, mask: np.ndarray) -> np.ndarray:
        obs = f.dynamic_features(self.st, self._dyn(), self.cfg.features)
        obs["agv_mask"] = self.obs0["agv_mask"]
        obs["decider"] = np.array([self.decider], dtype=np.int64)
        return self.agent.head(self.h, obs, mask)

    def _mask(self) -> np.ndarray:
        mask = np.zeros((1, self.N + 1), dtype=bool)
        mask[0, self.tid] = True
        mask[0, self.N] = self.n_active > 1
        return mask

    def run(self) -> tuple[list[tuple | None], dict]:
        if self.deadline is not None and time.monotonic() > self.deadline:
            return [None], self.stats
        self.h = self.agent.encoded(self.obs0)
        self._setup(self.h)
        self.clipf = float(self.W.clip)
        stats, deadline = self.stats, self.deadline
        act = self._decide()
        while True:
            stats["steps"] += 1
            if self._step1(act):
                routes = tuple(tuple(x) for x in self.routes[0][:self.ci.num_agvs])
                ev = evaluate(self.ci, routes)
                return [(routes, float(ev.objective), len(ev.violations))], stats
            if deadline is not None and time.monotonic() > deadline:
                return [None], stats
            act = self._decide()

    def _decide(self) -> int:
        """The decider's action: the actor's argmax (first by task index among exact ties; retire last)."""
        raw = self._scores()
        rt = raw[1:]
        i = int(rt.argmax())
        if not self.verify:
            # tanh is monotone: when the best score's logit leads every other's by more than the margin (and
            # more than float32 rounding of the logits), it is the actor's unique argmax.
            b = float(rt[i])
            rt[i] = -np.inf
            s2 = float(_max_reduce(rt))
            rt[i] = b
            r = float(raw[0]) if self.n_active > 1 else -math.inf
            top, nxt = (b, max(s2, r)) if b >= r else (r, b)
            if self.clipf * (math.tanh(top) - math.tanh(nxt)) >= MARGIN + TANH_SLACK:
                return self.tid[i] if b >= r else self.N
        return self._decide_exact(raw)

    def _decide_exact(self, raw: np.ndarray) -> int:
        """:meth:`_decide` from the float32 logits, the guard sending near-ties to the actor's own head."""
        N, stats = self.N, self.stats
        lt = np.tanh(raw)
        lt *= self.W.clip
        tl = lt[1:]
        i = int(tl.argmax())
        best = float(tl[i])
        second = float(np.partition(tl, -2)[-2]) if len(tl) > 1 else -math.inf
        act = self.tid[i]
        if self.n_active > 1:
            ret = float(lt[0])
            if ret > best:
                best, second, act = ret, best, N
            elif ret > second:
                second = ret
        if best == second and act != N:  # tasks tied exactly: the first by task index (the actor's argmax)
            act = min(self.tid[s] for s in np.flatnonzero(tl == tl[i]).tolist())
        if self.verify:
            mask = self._mask()
            ref = self._reference(mask)[0]
            mine = np.full(N + 1, NEG, dtype=np.float32)
            mine[self.tid] = tl
            if mask[0, N]:
                mine[N] = lt[0]
            stats["max_abs_logit_diff"] = max(stats["max_abs_logit_diff"],
                                              float(np.abs(ref[mask[0]] - mine[mask[0]]).max()))
            stats["raw_differing"] += int(int(ref.argmax()) != act)
        if best - second < MARGIN and not self._exact_tie(lt, best):
            stats["guarded"] += 1
            act = int(self._reference(self._mask())[0].argmax())
        return act

    def _step1(self, act: int) -> bool:
        """Apply the decider's action (``serve_slots``' recurrence); True when every task is served."""
        a, M = self.decider, self.M
        T = self.T
        if act == self.N:
            self.active[a] = False
            self.n_active -= 1
            T[a].fill(np.inf)
            self.A[1, a] = 0.0
            heapq.heappop(self.heap)
        else:
            j = act
            spd, loc = self.spd[a], self.locs[a]
            empty = self.dp.item(loc, j)
            arrive = self.t_free[a] + empty / spd
            release = self.release[j]
            start = arrive if arrive > release else release
            comp = start + self.ps[j] + self.loaded[j] / spd + self.ds[j]
            self.t_free[a] = comp
            if comp > self.t_max:
                self.t_max = comp
            self.locs[a] = M + j
            self.travelled[a] += empty + self.loaded[j]
            self.ntask[a] += 1
            self.n_served += 1
            self.served[j] = True
            self.routes[0][a].append(j)
            # j's slot takes the last slot's task.
            p, last = self.pos[j], self.C - 1
            if p != last:
                q = self.tid[last]
                T[:, p] = T[:, last]
                self.DT[p] = self.DT[last]
                self.Yt[:self.W.d + 1, p] = self.Yt[:self.W.d + 1, last]
                self.tid[p] = q
                self.pos[q] = p
            self.tid.pop()
            self.C = last
            self.Yt[self.W.split, last] = DEAD
            if 0 < last < self.width * 3 // 4:
                self._layout(last)
                T = self.T
            tS = comp * self.invS
            self.tS[a] = tS
            e = T[self.r_es + a]
            np.multiply(self.DT[:self.width, j], self.inv_spd_S[a], e)
            row = T[a]
            np.add(e, tS, row)
            np.maximum(row, self.v_rel, out=row)
            np.add(row, T[self.r_pld + a], row)
            self._agv(a)
            heapq.heapreplace(self.heap, (comp, self.prio[a], a))
        if self.n_served == self.n:
            return True
        self.decider = self.heap[0][2]
        return False


class _Multi(_Loop):
    """Rows of one instance object (greedy, sampled, forced starts, augmentations): :class:`_Single`'s layout
    with a leading row axis. The first decision is the env loop's (the actor's head, forced starts, the first
    draw); then per row the pending tasks in slots (a served task's slot takes the row's last pending one; the
    arrays are cut when every row has a quarter of its slots served; served slots get a glimpse key of
    :data:`DEAD` and are out of the argmax). Exact ties of greedy rows are broken by task index, as the actor's
    argmax breaks them; near-ties (closer than :data:`MARGIN`) go to the actor's own head."""

    def _setup(self, h: np.ndarray) -> None:
        st, dyn, W, M = self.env.st, self.env.dyn, self.W, self.M
        B = self.B
        m, n = int(st["m"][0]), int(st["n"][0])
        self.m, self.n = m, n
        d, sp = W.d, W.split
        S = float(st["scale"][0])
        self.S, self.invS = S, 1.0 / S
        self.spd = st["speed"][0, :m].copy()
        self.inv_spd_S = 1.0 / (self.spd * S)
        self.dp = st["dp"][0]  # (M + N, N): from every location to every pickup
        self.D = np.ascontiguousarray(st["dp"][0, M:M + n, :n])  # from each delivery to each pickup
        self.dback = st["dback"][0, :, :m]
        self.loc_xy = st["loc_xy"][:, :, :]  # per row (augmentations)
        self.release, self.ps, self.ds = st["release"][0, :n], st["ps"][0, :n], st["ds"][0, :n]
        self.loaded = st["loaded"][0, :n]
        self.maxd = st["maxd"][0, :m]
        self.has_range = np.isfinite(self.maxd)
        self.maxd_0 = np.where(self.has_range, self.maxd, 0.0)
        self.ranged = self.cfg.features == "v2r" and bool(self.has_range.any())  # the range slot
        self.Sms = S * float(st["mean_speed"][0])
        self.rts = float(st["rts"][0])
        self.ntask_den = max(1.0, n / m)
        self.k = float(st["k"][0])
        self.ids = np.arange(B)
        self.prio = st["prio"][:, :m].copy()
        self.t_free = dyn["t_free"][:, :m].copy()
        self.t_max = self.t_free.max(axis=1)
        self.loc = dyn["loc"][:, :m].copy()
        self.travelled = dyn["travelled"][:, :m].copy()
        self.ntask = dyn["ntask"][:, :m].copy()
        self.active = (dyn["active"][:, :m] & (np.arange(m)[None, :] < m)).copy()
        self.served = dyn["served"][:, :n].copy()
        self.n_served = self.served.sum(axis=1)
        self.n_active = self.active.sum(axis=1)
        self.decider = dyn["decider"].copy()
        self.greedy = self.is_greedy.copy()
        self.routes = [[[] for _ in range(M)] for _ in range(B)]
        # Slots (the env's reset: every task pending): slot s of every row holds task s at first.
        self.C = np.full(B, n)
        self.tid = np.tile(np.arange(n), (B, 1))
        self.pos = self.tid.copy()
        self.r_es, self.r_pld, self.r_rel = m, 2 * m, 3 * m
        self.r_due, self.r_own, self.r_oth = 3 * m + 1, 3 * m + 2, 3 * m + 3
        self.r_hd, self.r_due_inf, self.r_aw = 3 * m + 4, 3 * m + 5, 3 * m + 6
        T = np.zeros((B, 3 * m + 7, n))
        due = st["due"][0, :n]
        has_due = np.isfinite(due) & (st["dl_on"][0] > 0)
        T[:, self.r_rel] = self.release / S
        T[:, self.r_due] = np.where(has_due, due, 0.0) / S
        T[:, self.r_hd] = has_due
        T[:, self.r_due_inf] = np.where(has_due, due / S, np.inf)
        T[:, self.r_aw] = st["alpha"][0] * st["weight"][0, :n]
        T[:, 2 * m:3 * m] = ((self.ps[None, :] + self.loaded[None, :] / self.spd[:, None] + self.ds[None, :]) / S)
        self.tS = self.t_free / S
        T[:, m:2 * m] = self.dp[self.loc][:, :, :n] / self.spd[None, :, None] / S
        T[:, :m] = np.maximum(self.tS[:, :, None] + T[:, m:2 * m], T[:, self.r_rel:self.r_rel + 1]) + T[:, 2 * m:3 * m]
        T[:, :m][~self.active] = np.inf
        self.T = T
        self.all_due, self.any_due = bool(has_due.all()), bool(has_due.any())
        self.F = np.zeros((B, f.TASK_DYNAMIC, n))
        self.F[:, 0] = 1.0
        self.w0 = np.ascontiguousarray(W.w0t[list(_Single.FEATURE_ORDER)].T)  # (d, features)
        # AGV features transposed (one column per AGV, one more for retire: all zero).
        self.A = np.zeros((B, f.AGV_DYNAMIC + 1, m + 1), dtype=np.float32)
        self.A[:, -1, :m] = 1.0
        self.A[:, 1, :m] = self.active
        self._agvs(np.repeat(np.arange(B), m), np.tile(np.arange(m), B))
        self.flag = self.decider.copy()
        Y, hs1 = W.tokens(h, M, n)
        self.Ya = np.ascontiguousarray(np.concatenate([Y[:, :m], Y[:, M:M + 1]], axis=1)[:, :, sp:].transpose(0, 2, 1))
        self.glob = W.glob_col - sp
        self.Yt = np.zeros((B, sp + 1, n), dtype=np.float32)
        self.Yt[:, :d + 1] = hs1.transpose(0, 2, 1)
        SW = self.SW = W.single()
        q_static = W.q_static(h[:, 0]).astype(float)  # (B, 2d)
        self.q_static = q_static.astype(np.float32)
        self.ctx = W.ctx  # (Ka, 2d): [q0, the pointer query's context part]
        self.keysT = np.ascontiguousarray(SW.with_dead(SW.keys.transpose(1, 2, 0), 0.0)).astype(np.float32)
        self.val_out = SW.val_out.astype(np.float32)
        self.ptr_t = SW.ptr_t  # (sp + 1, d)
        self.ret_ptr = np.einsum("bk,kd->bd", self.Ya[:, :, m], W.ptr[sp:])  # retire's pointer key per row
        self.bias = np.zeros((B, n), dtype=np.float32)  # -inf on a served slot
        self.width = n

    def _agvs(self, r: np.ndarray, a: np.ndarray) -> None:
        """AGV features 3-9 of AGVs ``a`` of rows ``r`` (:meth:`_Single._agv`, vectorized)."""
        S, c, Sms, rts = self.S, f.CLIP, self.Sms, self.rts
        loc, tr, tf = self.loc[r, a], self.travelled[r, a], self.t_free[r, a]
        back = self.dback[loc, a] / self.spd[a]
        v = np.empty((7, len(r)))
        v[0:2] = self.loc_xy[self.ids[r], loc].T
        v[2] = self.ntask[r, a] / self.ntask_den
        v[3] = np.where(self.has_range[a], (self.maxd_0[a] - tr) / Sms, 0.0)
        v[4] = back * rts / S
        v[5] = tr / Sms * 0.1
        v[6] = (tf + back * rts) / S * 0.1
        _clip(v, -c, c, out=v)
        self.A[r, 3:10, a] = v.T

    def _layout(self, width: int) -> None:
        self.width = width
        self.T = np.ascontiguousarray(self.T[:, :, :width])
        self.F = np.ascontiguousarray(self.F[:, :, :width])
        self.Yt = np.ascontiguousarray(self.Yt[:, :, :width])
        self.bias = np.ascontiguousarray(self.bias[:, :width])

    def _keep(self, keep: np.ndarray) -> None:
        for k in ("T", "F", "Yt", "bias", "A", "Ya", "q_static", "ret_ptr", "t_free", "t_max", "loc",
                  "travelled", "ntask", "active", "served", "n_served", "n_active", "decider", "flag", "greedy",
                  "prio", "C", "tid", "pos", "tS", "ids"):
            setattr(self, k, getattr(self, k)[keep])
        self.h_rows = self.h_rows[keep]

    def _logits(self) -> tuple[np.ndarray, np.ndarray]:
        """Per live row the logits over the slots (served slots: -inf) and retire's (float32), the scores before
        tanh in ``self.raw`` / ``self.raw_ret``."""
        W, T, m = self.W, self.T, self.m
        L = len(self.ids)
        ar = np.arange(L)
        dec = self.decider
        t_now = self.t_free[ar, dec]
        tnS = (t_now * self.invS)[:, None, None]
        own = T[:, self.r_own]
        own[...] = T[ar, dec]
        T[ar, dec] = np.inf
        other = _min_reduce(T[:, :m], 1, None, T[:, self.r_oth])
        X = self.F
        np.subtract(T[:, self.r_rel:self.r_oth + 1], tnS, X[:, 1:5])
        if not self.all_due:
            np.multiply(X[:, 2], T[:, self.r_hd], X[:, 2])
        if self.any_due:
            x5 = X[:, 5]
            np.subtract(own, T[:, self.r_due_inf], x5)
            np.maximum(x5, 0.0, out=x5)
            if self.k == 1.0:
                np.multiply(x5, T[:, self.r_aw], X[:, 6])
            else:
                np.power(x5, self.k, X[:, 6])
                np.multiply(X[:, 6], T[:, self.r_aw], X[:, 6])
        X[:, 7] = T[ar, self.r_es + dec]
        np.subtract(other, own, X[:, 8])
        if self.ranged:
            X[:, f.RANGE_SLOT] = self._range_rows()
        Xf = np.empty(X.shape, dtype=np.float32)
        _clip(X, -f.CLIP, f.CLIP, out=Xf)
        d, sp, Yt, Ya = W.d, W.split, self.Yt, self.Ya
        hid = Yt[:, d + 1:sp]
        np.matmul(self.w0, Xf, out=hid)
        _clip(hid, 0.0, np.inf, out=hid)
        A = self.A
        A[ar, 0, self.flag] = 0.0
        A[ar, 0, dec] = 1.0
        a2 = A[:, 2, :m]
        np.subtract(self.tS, tnS[:, :, 0], out=a2)
        _clip(a2, -f.CLIP, f.CLIP, out=a2)
        ahid = Ya[:, d + 2:2 * d + 2]
        np.matmul(W.w0a.T, A, out=ahid)
        _clip(ahid, 0.0, np.inf, out=ahid)
        c, S = f.CLIP, self.S
        g = np.empty((L, f.GLOBAL_DYNAMIC))
        g[:, 0] = t_now / S * 0.1
        g[:, 1] = self.n_served / self.n
        g[:, 2] = self.n_active / m
        g[:, 3] = (self.t_max - t_now) / S
        _clip(g, -c, c, out=g)
        Ya[ar, self.glob:, dec] = g
        self.flag = dec.copy()
        y = Ya[ar, :, dec]  # (L, Ka): the decider's column
        q = y @ self.ctx
        q += self.q_static
        # The keys times each head's query: (H, L, head size) @ (H, head size, K + 1), the mask column's key 1.
        kq = np.matmul(q[:, :d].reshape(L, W.H, W.hd).transpose(1, 0, 2), self.keysT).transpose(1, 0, 2)
        kq[:, :, sp] = 1.0
        qp = q[:, d:]
        att = np.empty((L, W.H, m + 1 + self.width), dtype=np.float32)
        np.matmul(kq[:, :, sp + 1:], Ya, out=att[:, :, :m + 1])
        np.matmul(kq[:, :, :sp + 1], Yt, out=att[:, :, m + 1:])
        hb = _max_reduce(att, 2, None, None, True)
        np.subtract(att, hb, att)
        np.exp(att, att)
        np.divide(att, _add_reduce(att, 2, None, None, True), att)
        gy = np.empty((L, W.H, W.width + 1), dtype=np.float32)
        np.matmul(att[:, :, m + 1:], Yt.transpose(0, 2, 1), out=gy[:, :, :sp + 1])
        np.matmul(att[:, :, :m + 1], Ya.transpose(0, 2, 1), out=gy[:, :, sp + 1:])
        qs = gy.reshape(L, -1) @ self.val_out
        qs += qp
        kp = qs @ self.ptr_t.T  # (L, sp + 1)
        raw = self.raw = np.matmul(kp[:, None, :], Yt)[:, 0]
        raw += self.bias
        self.raw_ret = (qs * self.ret_ptr).sum(axis=1)
        lt = np.tanh(raw)
        lt *= W.clip
        return lt, W.clip * np.tanh(self.raw_ret)

    def _range_rows(self) -> np.ndarray:
        """(L, width) ``rl.features.range_price`` of the live rows' deciders over their slots."""
        st = self.env.st
        L = len(self.ids)
        ar = np.arange(L)
        d = self.decider
        out = np.zeros((L, self.width))
        has = self.has_range[d]
        if has.any():
            r, dd = ar[has], d[has]
            loc = self.loc[r, dd]
            tid = self.tid[r, :self.width]
            leg = self.dp[loc[:, None], tid] + self.loaded[tid]
            back_new = self.dback[self.M + tid, dd[:, None]] * self.rts
            back_now = self.dback[loc, dd] * self.rts
            out[r] = f.price_range(self.travelled[r, dd][:, None], leg, back_new, back_now[:, None],
                                   self.maxd[dd][:, None], st["mu"][0], st["a"][0], st["scale"][0])
        return out

    def _dyn_rows(self, sel: np.ndarray) -> dict[str, np.ndarray]:
        """The env-format dynamic state of live rows ``sel``."""
        M, N, m, n = self.M, self.N, self.m, self.n
        k = len(sel)
        dyn = {"t_free": np.zeros((k, M)), "loc": np.tile(np.arange(M), (k, 1)), "travelled": np.zeros((k, M)),
               "ntask": np.zeros((k, M)), "active": np.zeros((k, M), dtype=bool),
               "served": np.zeros((k, N), dtype=bool)}
        ids = self.ids[sel]
        dyn["t_free"][:] = self.env.st["avail"][ids]
        for key in ("t_free", "loc", "travelled", "ntask", "active"):
            dyn[key][:, :m] = getattr(self, key)[sel]
        dyn["served"][:, :n] = self.served[sel]
        dyn["decider"] = self.decider[sel].astype(np.int64)
        return dyn

    def _orig_mask(self, sel: np.ndarray) -> np.ndarray:
        mask = np.zeros((len(sel), self.N + 1), dtype=bool)
        mask[:, :self.n] = ~self.served[sel]
        mask[:, self.N] = self.n_active[sel] > 1
        return mask

    def _reference_rows(self, sel: np.ndarray, mask: np.ndarray) -> np.ndarray:
        ids = self.ids[sel]
        st = {k: v[ids] for k, v in self.env.st.items()}
        obs = f.dynamic_features(st, self._dyn_rows(sel), self.cfg.features)
        obs["agv_mask"] = (np.arange(self.M)[None, :] < self.m).repeat(len(sel), 0).astype(np.int8)
        obs["decider"] = self.decider[sel].astype(np.int64)
        return self.agent.head(self.h_rows[sel], obs, mask)

    def run(self) -> tuple[list[tuple | None], dict]:
        B = self.B
        if self.deadline is not None and time.monotonic() > self.deadline:
            return [None] * B, self.stats
        act = self._first_decision()
        self.h_rows = self.h
        results: list[tuple | None] = [None] * B
        ci = self.instances[int(self.env.slot_instance[0])]
        while True:
            self.stats["steps"] += 1
            finished = self._step_rows(act)
            if len(finished):
                for r in finished.tolist():
                    g = int(self.ids[r])
                    routes = tuple(tuple(x) for x in self.routes[g][:ci.num_agvs])
                    ev = evaluate(ci, routes)
                    results[g] = (routes, float(ev.objective), len(ev.violations))
                keep = np.setdiff1d(np.arange(len(self.ids)), finished)
                if len(keep) == 0:
                    break
                self._keep(keep)
            if self.deadline is not None and time.monotonic() > self.deadline:
                break
            act = self._decide_rows()
        return results, self.stats

    def _decide_rows(self) -> np.ndarray:
        """Per live row the action in the env's numbering (task index, or N: retire)."""
        N, W = self.N, self.W
        L = len(self.ids)
        ar = np.arange(L)
        lt, lt_ret = self._logits()
        can_retire = self.n_active > 1
        u = self._draw()
        live = np.empty((L, self.width + 1), dtype=bool)  # the pending slots, then retire
        live[:, :-1] = np.arange(self.width)[None, :] < self.C[:, None]
        live[:, -1] = can_retire
        val = np.empty((L, self.width + 1), dtype=np.float32)
        val[:, :-1] = lt
        val[:, -1] = lt_ret
        val = np.where(live, val, NEG)
        if u is not None:
            u = u[self.ids]
            us = np.empty((L, self.width + 1), dtype=np.float32)
            us[:, :-1] = u[ar[:, None], self.tid[:, :self.width]]
            us[:, -1] = u[:, N]
            val = np.where(self.greedy[:, None], val, gumbel(val, live, us))
        slot = val.argmax(axis=-1)
        top = np.partition(val, -2, axis=1)[:, -2:]
        gap = top[:, 1] - top[:, 0]
        act = np.where(slot == self.width, N, self.tid[ar, np.minimum(slot, self.width - 1)])
        close = np.flatnonzero(gap < MARGIN)
        if self.verify:
            sel = ar
            mask = self._orig_mask(sel)
            ref = self._reference_rows(sel, mask)
            mine = np.full((L, N + 1), NEG, dtype=np.float32)
            for r in range(L):
                live_slots = self.tid[r, :self.C[r]]
                mine[r, live_slots] = lt[r, :self.C[r]]
                if can_retire[r]:
                    mine[r, N] = lt_ret[r]
            self.stats["max_abs_logit_diff"] = max(self.stats["max_abs_logit_diff"],
                                                   float(np.abs(ref[mask] - mine[mask]).max()))
            rval = ref if u is None else np.where(self.greedy[:, None], ref, gumbel(ref, mask, u))
            self.stats["raw_differing"] += int((rval.argmax(axis=-1) != act)[gap >= MARGIN].sum())
        if len(close):
            guard = []
            for r in close.tolist():
                if self.greedy[r]:  # near-best actions tied on a tanh plateau need no guard
                    C = int(self.C[r])
                    if can_retire[r]:
                        lr, rw = np.append(lt[r, :C], lt_ret[r]), np.append(self.raw[r, :C], self.raw_ret[r])
                    else:
                        lr, rw = lt[r, :C], self.raw[r, :C]
                    if on_plateau(lr, rw, float(lr.max()), W.clip):
                        if slot[r] != self.width:  # tasks tied exactly: the first by task index
                            ties = np.flatnonzero(val[r, :C] == val[r, slot[r]])
                            act[r] = int(self.tid[r, ties].min())
                        continue
                guard.append(r)
            if guard:
                sel = np.array(guard)
                self.stats["guarded"] += len(sel)
                mask = self._orig_mask(sel)
                ref = self._reference_rows(sel, mask)
                if u is not None:
                    ref = np.where(self.greedy[sel, None], ref, gumbel(ref, mask, u[sel]))
                act[sel] = ref.argmax(axis=-1)
        return act

    def _step_rows(self, act: np.ndarray) -> np.ndarray:
        """Apply every live row's action (``serve_slots``' recurrence); the rows (live indices) now finished."""
        M, N, T = self.M, self.N, self.T
        L = len(self.ids)
        ar = np.arange(L)
        a = self.decider
        take = act != N
        rr = ar[~take]
        if len(rr):
            ra = a[rr]
            self.active[rr, ra] = False
            self.n_active[rr] -= 1
            T[rr, ra] = np.inf
            self.A[rr, 1, ra] = 0.0
        tr = ar[take]
        if len(tr):
            ta, tj = a[tr], act[tr]
            spd = self.spd[ta]
            empty = self.dp[self.loc[tr, ta], tj]
            comp = leg_completion(self.t_free[tr, ta], empty, spd, self.release[tj], self.ps[tj], self.loaded[tj],
                                  self.ds[tj])
            self.t_free[tr, ta] = comp
            self.t_max[tr] = np.maximum(self.t_max[tr], comp)
            self.loc[tr, ta] = M + tj
            self.travelled[tr, ta] += empty + self.loaded[tj]
            self.ntask[tr, ta] += 1
            self.served[tr, tj] = True
            self.n_served[tr] += 1
            for r, ag, jj in zip(self.ids[tr].tolist(), ta.tolist(), tj.tolist()):
                self.routes[r][ag].append(jj)
            # j's slot takes the row's last slot's task.
            p, last = self.pos[tr, tj], self.C[tr] - 1
            T[tr, :, p] = T[tr, :, last]
            d1 = self.W.d + 1
            self.Yt[tr[:, None], np.arange(d1)[None, :], p[:, None]] = self.Yt[tr[:, None], np.arange(d1)[None, :],
                                                                              last[:, None]]
            q = self.tid[tr, last]
            self.tid[tr, p] = q
            self.pos[tr, q] = p
            self.C[tr] = last
            self.Yt[tr, self.W.split, last] = DEAD
            self.bias[tr, last] = -np.inf
            cmax = int(self.C.max())
            if 0 < cmax < self.width * 3 // 4:
                self._layout(cmax)
                T = self.T
            tS = comp * self.invS
            self.tS[tr, ta] = tS
            wd = self.width
            e = self.D[tj[:, None], self.tid[tr, :wd]] * self.inv_spd_S[ta][:, None]
            T[tr, self.r_es + ta] = e
            T[tr, ta] = np.maximum(e + tS[:, None], T[tr, self.r_rel]) + T[tr, self.r_pld + ta]
            self._agvs(tr, ta)
        done = np.flatnonzero(self.n_served == self.n)
        t = np.where(self.active, self.t_free, np.inf)
        tie = t == t.min(axis=1, keepdims=True)
        self.decider = np.argmin(np.where(tie, self.prio, np.inf), axis=1)
        return done
