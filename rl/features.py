"""The observation of the objective-aware policy (``EnvConfig.features = "v2"``).

Split into what an episode never changes (the *static* part: the instance, its
objective weights and constraint modes) and what every decision changes (the
*dynamic* part), so that a policy can encode the static part once per instance
and update only the dynamic part per step (:mod:`rl.policy`, :mod:`rl.np_policy`).

Static features
    ``glob_s`` (:data:`GLOBAL_STATIC`): every objective weight and constraint
    mode of the instance, normalised: the four objective weights in
    time-equivalent units (``w_makespan``, ``w_mean``, ``w_dist * mean speed``,
    ``alpha * mean task weight * S^(k-1) * n``, each as its share of their sum
    and as ``log1p``), ``k - 1``, ``log1p(mu S^(a-1))``, ``zeta - 1``,
    ``balance`` and ``deadlines`` one-hot (hard / soft / off), return to start,
    range limits present, ``a - 1``, ``b - 1`` and the size (``n / 20``,
    ``m / 5``, ``n / (5 m)``). ``agv_s`` (:data:`AGV_STATIC`): start position,
    speed, availability, range limit. ``task_s`` (:data:`TASK_STATIC`): pickup
    and delivery positions, loaded leg, services, release, due, weight.
Dynamic features
    ``glob_d`` (:data:`GLOBAL_DYNAMIC`): time, share served, share of AGVs
    active, the partial plan's makespan ahead of now. ``agv_d``
    (:data:`AGV_DYNAMIC`): decider flag, active, time until free, position,
    tasks served, range left, time back to the start (with return to start).
    ``task_d`` (:data:`TASK_DYNAMIC`): served, release and due relative to now,
    the decider's completion and tardiness if it took the task next and its
    priced tardiness ``alpha w (tard / S)^k`` (0 with deadlines off), the
    decider's empty leg, the best completion of any other active AGV and the
    decider's lead over it. Slot 9 is 1 for a served or padded task; for a pending task it is 0 (``v2``:
    the same for every task a policy reads) or, with ``features = "v2r"``, the decider's *priced range excess*
    :func:`range_price` (0 without a range limit).

Times are divided by the instance scale ``S`` (``pack``: the mean duration of
a task) and positions are the key nodes' coordinates scaled to [0, 1]; an
augmentation (``rl.env`` ``augment``) reflects and transposes them (the eight
symmetries of the square): distances and times do not change, so the same
instance is seen from another side.
"""

from __future__ import annotations

import numpy as np

from hybrid_sched.evaluator import range_overrun, tardiness

CLIP = 50.0
GLOBAL_STATIC = 24
AGV_STATIC = 7
TASK_STATIC = 12
GLOBAL_DYNAMIC = 4
AGV_DYNAMIC = 10
TASK_DYNAMIC = 10
RANGE_SLOT = 9
"""The task slot that ``v2r`` gives :func:`range_price` (in ``v2`` every pending task's 0)."""
VERSIONS = ("v2", "v2r")
"""The objective-aware feature sets: ``v2r`` is ``v2`` with the range slot."""
STATIC_KEYS = ("glob_s", "agv_s", "task_s")
DYNAMIC_KEYS = ("glob_d", "agv_d", "task_d")


def static_features(st: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """(B, ...) float32 static features of packed instances ``st`` (see the module docstring)."""
    B, M = st["speed"].shape
    N = st["release"].shape[1]
    agv_real = np.arange(M)[None, :] < st["m"][:, None]
    task_real = np.arange(N)[None, :] < st["n"][:, None]
    S = st["scale"]
    n_f, m_f = st["n"].astype(float), st["m"].astype(float)
    mean_w = (st["weight"] * task_real).sum(axis=1) / n_f
    w = np.stack([st["w_mk"], st["w_mc"], st["w_d"] * st["mean_speed"],
                  st["alpha"] * st["dl_on"] * mean_w * S ** (st["k"] - 1.0) * n_f], axis=1)
    share = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    bal = np.stack([st["bal_hard"], st["bal_on"], 1.0 - st["bal_track"]], axis=1)
    dl = np.stack([st["dl_hard"], st["dl_on"] * (1.0 - st["dl_hard"]), 1.0 - st["dl_on"]], axis=1)
    has_range = np.isfinite(st["maxd"]) & agv_real
    glob = np.concatenate([
        share, np.log1p(w) / 3.0, (st["k"] - 1.0)[:, None],
        (np.log1p(st["mu"] * S ** (st["a"] - 1.0)) / 3.0)[:, None], (st["zeta"] - 1.0)[:, None], bal, dl,
        st["rts"][:, None], has_range.any(axis=1).astype(float)[:, None], (st["a"] - 1.0)[:, None],
        (st["b"] - 1.0)[:, None], (n_f / 20.0)[:, None], (m_f / 5.0)[:, None], (n_f / (5.0 * m_f))[:, None],
    ], axis=1)
    Sa = S[:, None]
    agv = np.zeros((B, M, AGV_STATIC))
    agv[..., 0:2] = st["loc_xy"][:, :M]
    agv[..., 2] = st["speed"] / st["mean_speed"][:, None]
    agv[..., 3] = st["avail"] / Sa
    agv[..., 4] = has_range
    agv[..., 5] = np.where(has_range, np.where(has_range, st["maxd"], 0.0) / (Sa * st["mean_speed"][:, None]), 0.0)
    agv[..., 6] = agv_real
    agv *= agv_real[:, :, None]
    has_due = np.isfinite(st["due"]) & task_real
    due = np.where(has_due, st["due"], 0.0)
    task = np.zeros((B, N, TASK_STATIC))
    task[..., 0:2] = st["pick_xy"]
    task[..., 2:4] = st["loc_xy"][:, M:]
    task[..., 4] = st["loaded"] / st["mean_speed"][:, None] / Sa
    task[..., 5] = (st["ps"] + st["ds"]) / Sa
    task[..., 6] = st["release"] / Sa * 0.1
    task[..., 7] = has_due
    task[..., 8] = np.where(has_due, (due - st["release"]) / Sa, 0.0)
    task[..., 9] = st["weight"] * st["dl_on"][:, None]
    task[..., 10] = st["weight"]
    task[..., 11] = task_real
    task *= task_real[:, :, None]
    return {"glob_s": _f32(glob), "agv_s": _f32(agv), "task_s": _f32(task)}


def range_price(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray]) -> np.ndarray:
    """(B, N) what taking each task next adds to the decider's range penalty, ``log1p(increase / S)``.

    The range term of the penalty (``mu max(0, distance - max_distance)^a``, the contract's section 4) of the
    decider's distance so far plus the task's empty and loaded legs, against its distance so far; with return
    to start both include the way back to the start (from the task's delivery, from where it is now), so the
    increase is never negative. 0 for an AGV without a range limit."""
    B, M = dyn["t_free"].shape
    rows = np.arange(B)
    d = dyn["decider"]
    maxd = st["maxd"][rows, d]
    has = np.isfinite(maxd)
    out = np.zeros(st["release"].shape)
    if not has.any():
        return out
    r, dd = rows[has], d[has]
    rts = st["rts"][r]
    leg = st["dp"][r, dyn["loc"][r, dd]] + st["loaded"][r]  # (R, N)
    back_new = st["dback"][r, M:, :][np.arange(len(r)), :, dd] * rts[:, None]  # from each delivery (R, N)
    back_now = st["dback"][r, dyn["loc"][r, dd], dd] * rts
    out[r] = price_range(dyn["travelled"][r, dd][:, None], leg, back_new, back_now[:, None], maxd[has][:, None],
                         st["mu"][r, None], st["a"][r, None], st["scale"][r, None])
    return out


def price_range(tr, leg, back_new, back_now, maxd, mu, a, scale):
    """:func:`range_price` from its parts (arrays that broadcast; ``rl.fast_decode`` calls it with its own):
    ``log1p(max(0, mu max(0, tr + leg + back_new - maxd)^a - mu max(0, tr + back_now - maxd)^a) / scale)``."""
    inc = mu * range_overrun(tr + leg + back_new, maxd) ** a - mu * range_overrun(tr + back_now, maxd) ** a
    return np.log1p(np.maximum(inc, 0.0) / scale)


def dynamic_features(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray],
                     version: str = "v2") -> dict[str, np.ndarray]:
    """(B, ...) float32 dynamic features of the slots' state ``dyn`` (see the module docstring); ``version``
    ``"v2r"`` fills the range slot."""
    B, M = dyn["t_free"].shape
    N = st["release"].shape[1]
    rows = np.arange(B)
    agv_real = np.arange(M)[None, :] < st["m"][:, None]
    task_real = np.arange(N)[None, :] < st["n"][:, None]
    S = st["scale"][:, None]
    d = dyn["decider"]
    t_now = dyn["t_free"][rows, d][:, None]
    active = dyn["active"] & agv_real
    spd = st["speed"]
    L = st["dp"].shape[1]
    # If AGV a took task j next: completion time (B, M, N), the recurrence of evaluator.serve.
    empty = np.take(st["dp"].reshape(B * L, N), (rows[:, None] * L + dyn["loc"]).ravel(), axis=0).reshape(B, M, N)
    arrive = dyn["t_free"][:, :, None] + empty / spd[:, :, None]
    start = np.maximum(arrive, st["release"][:, None, :])
    comp = start + st["ps"][:, None, :] + st["loaded"][:, None, :] / spd[:, :, None] + st["ds"][:, None, :]
    own = comp[rows, d]
    due = st["due"]
    has_due = np.isfinite(due) & (st["dl_on"][:, None] > 0)
    own_tard = np.where(has_due, tardiness(own, due), 0.0)
    others = active.copy()
    others[rows, d] = False
    other_comp = np.where(others[:, :, None], comp, np.inf).min(axis=1)
    finite = np.isfinite(other_comp)
    other_rel = np.where(finite, (other_comp - t_now) / S, CLIP)
    lead = np.where(finite, (other_comp - own) / S, CLIP)

    agv = np.zeros((B, M, AGV_DYNAMIC))
    agv[rows, d, 0] = 1.0
    agv[..., 1] = active
    agv[..., 2] = (dyn["t_free"] - t_now) / S
    agv[..., 3:5] = st["loc_xy"][rows[:, None], dyn["loc"]]
    agv[..., 5] = dyn["ntask"] / np.maximum(1.0, st["n"][:, None] / st["m"][:, None])
    has_range = np.isfinite(st["maxd"])
    left = np.where(has_range, st["maxd"] - dyn["travelled"], 0.0) / (S * st["mean_speed"][:, None])
    agv[..., 6] = np.where(has_range, left, 0.0)
    back = st["dback"][rows[:, None], dyn["loc"], np.arange(M)[None, :]] / spd  # time from loc back to start
    agv[..., 7] = back * st["rts"][:, None] / S
    agv[..., 8] = dyn["travelled"] / (S * st["mean_speed"][:, None]) * 0.1
    agv[..., 9] = (dyn["t_free"] + back * st["rts"][:, None]) / S * 0.1  # finishing time if it stopped now
    agv *= agv_real[:, :, None]

    task = np.zeros((B, N, TASK_DYNAMIC))
    task[..., 0] = dyn["served"]
    task[..., 1] = (st["release"] - t_now) / S
    task[..., 2] = np.where(has_due, (np.where(has_due, due, 0.0) - t_now) / S, 0.0)
    task[..., 3] = (own - t_now) / S
    task[..., 4] = own_tard / S
    task[..., 5] = st["alpha"][:, None] * st["weight"] * (own_tard / S) ** st["k"][:, None]
    task[..., 6] = empty[rows, d] / spd[rows, d][:, None] / S
    task[..., 7] = other_rel
    task[..., 8] = lead
    done = dyn["served"] | ~task_real
    task[..., RANGE_SLOT] = np.where(done, 1.0, range_price(st, dyn)) if version == "v2r" else done
    task *= task_real[:, :, None]

    finish = np.where(agv_real, dyn["t_free"], -np.inf).max(axis=1)
    glob = np.stack([
        t_now[:, 0] / st["scale"] * 0.1,
        (dyn["served"] & task_real).sum(axis=1) / st["n"],
        active.sum(axis=1) / st["m"],
        (finish - t_now[:, 0]) / st["scale"],
    ], axis=1)
    return {"glob_d": _f32(glob), "agv_d": _f32(agv), "task_d": _f32(task)}


def _f32(a: np.ndarray) -> np.ndarray:
    return np.clip(a, -CLIP, CLIP).astype(np.float32)


SYMMETRIES = 8
"""Reflections and transpositions of the unit square applied to positions (augmentations)."""


def transform_xy(xy: np.ndarray, op: int) -> np.ndarray:
    """Positions in [0, 1]^2 under symmetry ``op`` (bit 0: x -> 1 - x, bit 1: y -> 1 - y, bit 2: swap)."""
    out = np.array(xy, dtype=float, copy=True)
    if op & 1:
        out[..., 0] = 1.0 - out[..., 0]
    if op & 2:
        out[..., 1] = 1.0 - out[..., 1]
    if op & 4:
        out = out[..., ::-1].copy()
    return out
