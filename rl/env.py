"""The dispatch MDP: one environment and its batched numpy twin.

Observations
    The global state, padded to ``max_agvs`` AGVs and ``max_tasks`` tasks:
    ``agv`` (per-AGV features), ``task`` (per-task features), ``glob``
    (episode features), ``agv_mask`` / ``task_mask`` (1 for real tokens) and
    ``decider`` (the AGV that decides now). Times are divided by a
    per-instance scale ``S`` (the mean duration of a task: mean empty leg,
    loaded leg and both services) and taken relative to the decision time,
    so one policy serves many sizes. The action mask is ``info["action_mask"]``.
Constraints
    At each decision the active AGV that becomes free first (ties: lowest
    index) picks a pending task (``action = task index``) or retires for the
    rest of the episode (``action = max_tasks``). Served and padded tasks are
    masked; retiring is masked when no other active AGV is left. Every
    assignment and order (the optimal one included) can be built this way.
Finish condition
    ``terminated`` once every task is served; never ``truncated``.
Reward
    ``reward_mode="objective"``: ``(F(previous partial plan) - F(new partial
    plan)) / reward_scale``, with ``F(empty) = 0`` and ``F`` of a partial plan
    the evaluator's objective without the unserved-task term; on the last
    step ``F`` is ``evaluate(ci, routes).objective`` itself, so the episode
    return is exactly ``-objective / reward_scale``.
    ``reward_mode="terminal"``: 0 until the last step, which pays
    ``-evaluate(ci, routes).objective / reward_scale`` (the same return without
    the swings of partial-plan penalties).
    ``reward_mode="structured"`` (paper Table 1): +100 per task completed, +1
    per time unit it finishes before its due time, -0.1 per time unit the AGV
    waits at the pickup for the release, divided by ``reward_scale``.
    With ``dynamic_penalty`` the step also pays ``lambda . c + mu/2 |c|^2`` on
    the violations ``c`` (balance, tardiness, range; in units of ``S``) it
    causes, with multipliers set by the trainer (:meth:`set_multipliers`).
    ``info["violations"]`` always reports ``c``.

:class:`DispatchEnv` times every step with :func:`hybrid_sched.evaluator.serve`
and scores partial plans with :func:`hybrid_sched.evaluator.evaluate`.
:class:`DispatchVectorEnv` steps hundreds of instances at once with the same
recurrence in numpy (:func:`hybrid_sched.batch_eval.serve_slots` and
:func:`~hybrid_sched.batch_eval.slot_partial_objective`, the evaluator's
batched twin, held equal to it by a test) and scores every finished schedule
with :func:`evaluate`. Neither environment writes a formula of the objective:
tardiness, the balance gap, the range overrun and the partial-plan objective
come from :mod:`hybrid_sched.evaluator` (or its twin); a test holds the two
environments equal action by action. Autoreset mode of the vector env:
``SAME_STEP`` (a finished slot is reset inside the same ``step``; the returned
observation is the new episode's first one, the finished episode's figures are
in ``info["final_info"]``).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hybrid_sched.batch_eval import leg_completion, serve_slots, slot_partial_objective
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import (
    HARD_TOLERANCE,
    balance_gap,
    evaluate,
    partial_objective,
    range_overrun,
    serve,
    tardiness,
)
from hybrid_sched.model import node_positions
from rl.collision import COLLISION_REWARD, CollisionTracker

ENV_ID = "hybrid_sched/Dispatch-v0"
AGV_FEATURES = 10
TASK_FEATURES = 16
GLOBAL_FEATURES = 5
CONSTRAINTS = ("balance", "tardiness", "range")
CLIP = 50.0
REWARD_MODES = ("objective", "terminal", "log_terminal", "structured")
LOG_FLOOR = 1e-3
"""``log_terminal``: ``-log((F + c) / (scale + c))`` with ``c = LOG_FLOOR * scale`` (an objective of 0 stays finite)."""
FEATURE_SETS = ("v1", "v2", "v2r")
TASK_REWARD, EARLY_REWARD, IDLE_REWARD = 100.0, 1.0, -0.1  # paper Table 1


class InvalidActionError(ValueError):
    """An action the mask forbids (a served or padded task, or a forbidden retire)."""


@dataclass(frozen=True)
class EnvConfig:
    """What shapes the MDP (not the instance distribution).

    Attributes
    ----------
    max_agvs, max_tasks
        Padding sizes of the observation; larger instances are refused.
    reward_mode
        ``objective`` (difference of F), ``terminal`` (-F at the end), ``log_terminal`` (``-log(F / scale)`` at
        the end: every instance's relative gain weighs the same, where ``-F / scale`` lets an instance with a
        plan 100x its rule's outweigh one whose rule is 100x worse than a good plan) or ``structured``
        (paper Table 1).
    reward_scale
        ``"rule"``: divide rewards by the objective of the shortest-distance-first
        rule on the instance (objective mode) or by 100 (structured mode);
        a number: divide by it.
    dynamic_penalty
        Subtract ``lambda . c + mu/2 |c|^2`` per step (multipliers from the trainer).
    invalid_action
        ``raise`` (default) or ``first_valid`` (take the lowest valid action
        instead; only for random-action checkers such as ``check_env``).
    features
        ``v1``: the observation above (``agv``, ``task``, ``glob``);
        ``v2``: static and dynamic parts apart, with every objective weight
        and constraint mode (:mod:`rl.features`).
    hard_violation_cost
        With ``terminal`` rewards, the last step also pays ``-cost`` per hard
        constraint the finished plan breaks (``len(evaluate(...).violations)``:
        the first key of :func:`hybrid_sched.evaluator.plan_key`), in units of
        ``reward_scale``; 0 (default): the objective alone.
    collisions
        Collision-aware mode (:mod:`rl.collision`, graph and grid maps): the structured reward pays
        -500 per conflict the step's task adds to the naive timed paths, and ``info["congestion"]``
        holds the congestion features. Off by default.
    feasibility_masks
        Narrow the action mask (:func:`feasibility_masks`): no action that breaks a hard deadline
        for sure, no task that takes the decider past its range while another is allowed. Off by
        default (the MDP of the models trained before it).
    range_mask
        With ``feasibility_masks``: also the range layer (a heuristic: range limits are soft).
    """

    max_agvs: int = 8
    max_tasks: int = 24
    reward_mode: str = "objective"
    reward_scale: str | float = "rule"
    dynamic_penalty: bool = False
    invalid_action: str = "raise"
    features: str = "v1"
    hard_violation_cost: float = 0.0
    collisions: bool = False
    feasibility_masks: bool = False
    range_mask: bool = True

    def __post_init__(self) -> None:
        if self.features not in FEATURE_SETS:
            raise ValueError(f"features: expected one of {FEATURE_SETS}, got {self.features!r}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode: expected one of {REWARD_MODES}, got {self.reward_mode!r}")
        if self.invalid_action not in ("raise", "first_valid"):
            raise ValueError(f"invalid_action: expected raise or first_valid, got {self.invalid_action!r}")
        if not isinstance(self.reward_scale, str) and not self.reward_scale > 0:
            raise ValueError(f"reward_scale: must be 'rule' or > 0, got {self.reward_scale!r}")
        if isinstance(self.reward_scale, str) and self.reward_scale != "rule":
            raise ValueError(f"reward_scale: must be 'rule' or a number, got {self.reward_scale!r}")


def log_ratio(f, scale):
    """``log((f + c) / (scale + c))``, ``c = LOG_FLOOR * scale`` (the ``log_terminal`` reward's loss)."""
    c = LOG_FLOOR * scale
    return np.log((f + c) / (scale + c))


def observation_space(cfg: EnvConfig) -> spaces.Dict:
    """The single-instance observation space."""
    m, n = cfg.max_agvs, cfg.max_tasks
    box = lambda *shape: spaces.Box(-CLIP, CLIP, shape=shape, dtype=np.float32)  # noqa: E731
    if cfg.features in ("v2", "v2r"):
        from rl import features as f

        return spaces.Dict({
            "glob_s": box(f.GLOBAL_STATIC), "agv_s": box(m, f.AGV_STATIC), "task_s": box(n, f.TASK_STATIC),
            "glob_d": box(f.GLOBAL_DYNAMIC), "agv_d": box(m, f.AGV_DYNAMIC), "task_d": box(n, f.TASK_DYNAMIC),
            "agv_mask": spaces.MultiBinary(m), "task_mask": spaces.MultiBinary(n), "decider": spaces.Discrete(m),
        })
    return spaces.Dict({
        "agv": box(m, AGV_FEATURES),
        "task": box(n, TASK_FEATURES),
        "glob": box(GLOBAL_FEATURES),
        "agv_mask": spaces.MultiBinary(m),
        "task_mask": spaces.MultiBinary(n),
        "decider": spaces.Discrete(m),
    })


# -- packing one instance into padded arrays -----------------------------------
def pack(ci: CompiledInstance, cfg: EnvConfig, rule: bool = True) -> dict[str, np.ndarray]:
    """Padded per-instance arrays (the static part of a slot of the vector env).

    Locations: ``loc < max_agvs`` is AGV ``loc``'s start; ``max_agvs + j`` is
    task ``j``'s delivery node. ``rule=False`` skips the rule schedule
    (``rule_obj`` NaN; only for rollouts without rewards).
    """
    m, n = ci.num_agvs, ci.num_tasks
    M, N = cfg.max_agvs, cfg.max_tasks
    if m > M or n > N:
        raise ValueError(f"instance {ci.instance.name!r}: {m} AGVs and {n} tasks exceed the environment's "
                         f"max_agvs={M}, max_tasks={N}")
    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    loc_key = np.zeros(M + N, dtype=np.int64)
    loc_key[:m] = ci.agv_start
    loc_key[M:M + n] = ci.delivery
    loc_real = np.zeros(M + N, dtype=bool)
    loc_real[:m] = True
    loc_real[M:M + n] = True
    dp = np.zeros((M + N, N))
    dp[np.ix_(loc_real, np.arange(N) < n)] = ci.dist[np.ix_(loc_key[loc_real], ci.pickup)]
    dback = np.zeros((M + N, M))
    dback[np.ix_(loc_real, np.arange(M) < m)] = ci.dist[np.ix_(loc_key[loc_real], ci.agv_start)]

    pts = np.array(node_positions(inst.map.nodes, ci.key_nodes), dtype=float)  # not a dict of every grid cell
    lo, span = pts.min(axis=0), np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-9)
    key_xy = (pts - lo) / span
    loc_xy = np.zeros((M + N, 2))
    loc_xy[loc_real] = key_xy[loc_key[loc_real]]
    pick_xy = np.zeros((N, 2))
    pick_xy[:n] = key_xy[ci.pickup]

    def pad(values, size, fill):
        out = np.full(size, fill, dtype=float)
        out[:len(values)] = values
        return out

    mean_speed = float(ci.speed.mean())
    services = ci.pickup_service + ci.delivery_service
    empty_mean = dp[loc_real][:, :n].mean(axis=0)
    scale = float(np.mean(empty_mean / mean_speed + ci.loaded_dist / mean_speed + services))
    scale = scale if scale > 1e-9 else 1.0
    if rule:
        from solvers.rule import dispatch_shortest_first

        rule_obj = evaluate(ci, dispatch_shortest_first(ci)).objective
        rule_obj = rule_obj if rule_obj > 1e-9 else 1.0
    else:
        rule_obj = math.nan
    if cfg.reward_scale == "rule":
        rscale = TASK_REWARD if cfg.reward_mode == "structured" else rule_obj
    else:
        rscale = float(cfg.reward_scale)
    return {
        "m": np.int64(m), "n": np.int64(n),
        "speed": pad(ci.speed, M, 1.0), "avail": pad(ci.available_at, M, 0.0),
        "maxd": pad(ci.max_distance, M, math.inf),
        "release": pad(ci.release, N, 0.0), "ps": pad(ci.pickup_service, N, 0.0),
        "ds": pad(ci.delivery_service, N, 0.0), "due": pad(ci.due, N, math.inf),
        "weight": pad(ci.weight, N, 0.0), "loaded": pad(ci.loaded_dist, N, 0.0),
        "dp": dp, "dback": dback, "loc_xy": loc_xy, "pick_xy": pick_xy,
        "w_mk": np.float64(obj.makespan), "w_mc": np.float64(obj.mean_completion),
        "w_d": np.float64(obj.distance), "alpha": np.float64(obj.alpha), "k": np.float64(obj.k),
        "mu": np.float64(con.mu), "a": np.float64(con.a), "b": np.float64(con.b), "zeta": np.float64(con.zeta),
        "bal_on": np.float64(con.balance == "soft"), "bal_track": np.float64(con.balance != "off"),
        "bal_hard": np.float64(con.balance == "hard"), "dl_hard": np.float64(con.deadlines == "hard"),
        "dl_on": np.float64(con.deadlines != "off"), "rts": np.float64(con.return_to_start),
        "prio": np.arange(M, dtype=np.float64),
        "scale": np.float64(scale), "rscale": np.float64(rscale), "mean_speed": np.float64(mean_speed),
        "rule_obj": np.float64(rule_obj),
    }


_PACKS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def packed(ci: CompiledInstance, cfg: EnvConfig, rule: bool = True) -> dict[str, np.ndarray]:
    """:func:`pack`, kept per instance object (while it lives) for the fields it reads, its arrays read-only:
    the decoders build their batch from it on every call (greedy, then multi-start or sampled rows on the
    same instance)."""
    key = (cfg.max_agvs, cfg.max_tasks, bool(rule), cfg.reward_mode, cfg.reward_scale)
    per = _PACKS.get(ci)
    if per is None:
        per = _PACKS[ci] = {}
    hit = per.get(key)
    if hit is None:
        hit = pack(ci, cfg, rule=rule)
        for v in hit.values():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
        per[key] = hit
    return hit


def stack(packs: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack packed instances along a new leading batch axis."""
    return {k: np.stack([p[k] for p in packs]) for k in packs[0]}


# -- observation (shared by both environments) ---------------------------------
def observe(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray], cfg: EnvConfig,
            static: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Observation batch from static arrays ``st`` and dynamic state ``dyn`` (leading axis B);
    ``static``: the ``v2`` static features of ``st`` when already computed."""
    M, N = cfg.max_agvs, cfg.max_tasks
    if cfg.features in ("v2", "v2r"):
        from rl.features import dynamic_features, static_features

        out = {**(static_features(st) if static is None else static), **dynamic_features(st, dyn, cfg.features)}
        out["agv_mask"] = (np.arange(M)[None, :] < st["m"][:, None]).astype(np.int8)
        out["task_mask"] = (np.arange(N)[None, :] < st["n"][:, None]).astype(np.int8)
        out["decider"] = dyn["decider"].astype(np.int64)
        return out
    B = dyn["t_free"].shape[0]
    rows = np.arange(B)
    agv_real = np.arange(M)[None, :] < st["m"][:, None]
    task_real = np.arange(N)[None, :] < st["n"][:, None]
    S = st["scale"][:, None]
    d = dyn["decider"]
    t_now = dyn["t_free"][rows, d][:, None]
    active = dyn["active"] & agv_real

    # If AGV a took task j next: completion time (B, M, N), same recurrence as serve.
    spd = st["speed"]
    L = st["dp"].shape[1]
    empty = np.take(st["dp"].reshape(B * L, N), (rows[:, None] * L + dyn["loc"]).ravel(), axis=0)
    empty = empty.reshape(B, M, N)  # empty leg of every AGV to every pickup
    arrive = dyn["t_free"][:, :, None] + empty / spd[:, :, None]
    start = np.maximum(arrive, st["release"][:, None, :])
    comp = start + st["ps"][:, None, :] + st["loaded"][:, None, :] / spd[:, :, None] + st["ds"][:, None, :]
    own = comp[rows, d]  # (B, N)
    due = st["due"]
    has_due = np.isfinite(due)
    own_tard = tardiness(own, due)
    others = active.copy()
    others[rows, d] = False
    other_comp = np.where(others[:, :, None], comp, np.inf).min(axis=1)
    other_rel = np.where(np.isfinite(other_comp), (other_comp - t_now) / S, CLIP)

    agv = np.zeros((B, M, AGV_FEATURES))
    agv[rows, d, 0] = 1.0
    agv[..., 1] = active
    agv[..., 2] = (dyn["t_free"] - t_now) / S
    agv[..., 3] = dyn["t_free"] / S * 0.1
    agv[..., 4] = dyn["ntask"] / np.maximum(1.0, st["n"][:, None] / st["m"][:, None])
    has_range = np.isfinite(st["maxd"])
    left = np.where(has_range, st["maxd"] - dyn["travelled"], 0.0) / (S * st["mean_speed"][:, None])
    agv[..., 5] = np.where(has_range, left, CLIP)
    agv[..., 6:8] = st["loc_xy"][rows[:, None], dyn["loc"]]
    agv[..., 8] = spd / st["mean_speed"][:, None]
    agv[..., 9] = agv_real
    agv *= agv_real[:, :, None]

    task = np.zeros((B, N, TASK_FEATURES))
    task[..., 0] = dyn["served"]
    task[..., 1] = (st["release"] - t_now) / S
    task[..., 2] = has_due
    task[..., 3] = np.where(has_due, (np.where(has_due, due, 0.0) - t_now) / S, 0.0)
    task[..., 4] = st["loaded"] / st["mean_speed"][:, None] / S
    task[..., 5] = (st["ps"] + st["ds"]) / S
    task[..., 6] = (own - t_now) / S
    task[..., 7] = own_tard / S
    task[..., 8] = empty[rows, d] / spd[rows, d][:, None] / S
    task[..., 9] = other_rel
    task[..., 10] = st["weight"]
    task[..., 11:13] = st["pick_xy"]
    task[..., 13:15] = st["loc_xy"][:, M:, :]
    task[..., 15] = task_real
    task *= task_real[:, :, None]

    n_f = st["n"].astype(float)
    glob = np.stack([
        t_now[:, 0] / st["scale"] * 0.1,
        (dyn["served"] & task_real).sum(axis=1) / n_f,
        active.sum(axis=1) / st["m"],
        n_f / 20.0,
        st["m"] / 5.0,
    ], axis=1)
    return {
        "agv": np.clip(agv, -CLIP, CLIP).astype(np.float32),
        "task": np.clip(task, -CLIP, CLIP).astype(np.float32),
        "glob": np.clip(glob, -CLIP, CLIP).astype(np.float32),
        "agv_mask": agv_real.astype(np.int8),
        "task_mask": task_real.astype(np.int8),
        "decider": d.astype(np.int64),
    }


def action_masks(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray], cfg: EnvConfig) -> np.ndarray:
    """(B, max_tasks + 1) bool: pending real tasks, then retire (another active AGV left);
    with ``cfg.feasibility_masks`` narrowed by :func:`feasibility_masks`."""
    N = cfg.max_tasks
    task_real = np.arange(N)[None, :] < st["n"][:, None]
    pending = task_real & ~dyn["served"]
    agv_real = np.arange(cfg.max_agvs)[None, :] < st["m"][:, None]
    can_retire = (dyn["active"] & agv_real).sum(axis=1) > 1
    mask = np.concatenate([pending, can_retire[:, None]], axis=1)
    return feasibility_masks(st, dyn, mask, cfg.range_mask) if cfg.feasibility_masks else mask


def _late(completion: np.ndarray, due: np.ndarray) -> np.ndarray:
    """A completion past its due time by more than the evaluator's tolerance (a broken hard deadline)."""
    return tardiness(completion, due) > HARD_TOLERANCE * np.maximum(1.0, np.where(np.isfinite(due), due, 0.0))


def feasibility_masks(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray], mask: np.ndarray,
                      range_layer: bool = True) -> np.ndarray:
    """``mask`` without the actions that break a hard deadline for sure, then without the tasks that
    would take the decider past its range; a layer that would leave a row no action (no task, for
    the range layer) is dropped in that row, so every row keeps a valid action.

    Hard deadlines (rows with ``deadlines: hard``), exact: the earliest completion of a task by an
    AGV only grows as the AGV takes other tasks first (triangle inequality of shortest paths,
    non-negative services), so with ``C_b(i)`` the completion of pending task ``i`` by active AGV
    ``b`` straight from its current state,

    - task ``j`` is masked when the decider would finish it late while another active AGV can
      still finish it on time (every plan with this action breaks ``j``'s deadline);
    - a pending hard-due task ``i`` is *critical* when no other active AGV can finish it on time
      but the decider can; then retiring is masked, and so is every task ``j != i`` after which
      the decider could no longer finish ``i`` on time.

    Range limits (rows with a ``max_distance``; soft in the format, so a heuristic): task ``j`` is
    masked when the decider's distance so far, plus its legs to ``j`` (plus the way back to its start
    with ``return_to_start``, a lower bound on its final distance) exceeds its ``max_distance``,
    as long as another task stays allowed (retiring alone is not enough: it would hand the rest on).
    ``range_layer=False`` leaves it out.
    """
    B, L = mask.shape
    N = L - 1
    M = dyn["t_free"].shape[1]
    out = mask.copy()
    d = dyn["decider"].astype(np.int64)
    pending = mask[:, :N]

    def layer(rows: np.ndarray, forbid: np.ndarray, need_task: bool) -> None:
        cand = out[rows] & ~forbid
        keep = cand[:, :N].any(axis=1) if need_task else cand.any(axis=1)
        out[rows[keep]] = cand[keep]

    hard = np.flatnonzero((st["dl_hard"] > 0) & pending.any(axis=1))
    if len(hard):
        s = {k: st[k][hard] for k in ("dp", "speed", "release", "ps", "loaded", "ds", "due", "m")}
        r = np.arange(len(hard))
        loc, t_free, dd = dyn["loc"][hard], dyn["t_free"][hard], d[hard]
        empty = s["dp"][r[:, None], loc]  # (R, M, N): every AGV's empty leg to every pickup
        comp = leg_completion(t_free[:, :, None], empty, s["speed"][:, :, None], s["release"][:, None, :],
                           s["ps"][:, None, :], s["loaded"][:, None, :], s["ds"][:, None, :])
        others = dyn["active"][hard] & (np.arange(M)[None, :] < s["m"][:, None])
        others[r, dd] = False
        other_best = np.where(others[:, :, None], comp, np.inf).min(axis=1)
        own = comp[r, dd]  # (R, N)
        due = s["due"]
        hd = pending[hard] & np.isfinite(due)
        own_late = _late(own, due)
        others_can = ~_late(other_best, due)
        forbid = np.zeros((len(hard), L), dtype=bool)
        forbid[:, :N] = hd & own_late & others_can
        critical = hd & ~own_late & ~others_can
        if critical.any():
            forbid[:, N] = critical.any(axis=1)
            rc = np.flatnonzero(critical.any(axis=1))
            K = int(critical[rc].sum(axis=1).max())
            ci = np.argsort(~critical[rc], axis=1, kind="stable")[:, :K]  # critical columns first
            cvalid = np.take_along_axis(critical[rc], ci, axis=1)  # (R', K)
            spd = s["speed"][rc, dd[rc]][:, None, None]
            after = leg_completion(own[rc][:, :, None], s["dp"][rc[:, None, None], M + np.arange(N)[None, :, None],
                                                              ci[:, None, :]],
                                spd, np.take_along_axis(s["release"][rc], ci, axis=1)[:, None, :],
                                np.take_along_axis(s["ps"][rc], ci, axis=1)[:, None, :],
                                np.take_along_axis(s["loaded"][rc], ci, axis=1)[:, None, :],
                                np.take_along_axis(s["ds"][rc], ci, axis=1)[:, None, :])  # (R', N, K)
            lost = _late(after, np.take_along_axis(due[rc], ci, axis=1)[:, None, :]) & cvalid[:, None, :]
            lost &= ci[:, None, :] != np.arange(N)[None, :, None]  # taking i itself does not lose i
            forbid[rc, :N] |= lost.any(axis=2)
        layer(hard, forbid, need_task=False)

    ranged = np.flatnonzero(np.isfinite(st["maxd"][np.arange(B), d]) & pending.any(axis=1) & range_layer)
    if len(ranged):
        r, dd = ranged, d[ranged]
        leg = st["dp"][r, dyn["loc"][r, dd]] + st["loaded"][r]  # (R, N)
        back = np.where(st["rts"][r, None] > 0, st["dback"][r, M:, :][np.arange(len(r)), :, dd], 0.0)
        over = dyn["travelled"][r, dd][:, None] + leg + back > st["maxd"][r, dd][:, None]
        forbid = np.zeros((len(r), L), dtype=bool)
        forbid[:, :N] = over
        layer(ranged, forbid, need_task=True)
    return out


def next_decider(st: dict[str, np.ndarray], dyn: dict[str, np.ndarray], cfg: EnvConfig) -> np.ndarray:
    """The active AGV free first (ties: lowest ``st["prio"]`` when given, else lowest index), per row."""
    agv_real = np.arange(cfg.max_agvs)[None, :] < st["m"][:, None]
    t = np.where(dyn["active"] & agv_real, dyn["t_free"], np.inf)
    if "prio" not in st:
        return np.argmin(t, axis=1)
    tie = t == t.min(axis=1, keepdims=True)
    return np.argmin(np.where(tie, st["prio"], np.inf), axis=1)


def _obs_row(obs: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    out = {k: v[i] for k, v in obs.items()}
    out["decider"] = int(out["decider"])
    return out


def _resolve_action(action: int, mask: np.ndarray, cfg: EnvConfig, where: str) -> int:
    a = int(action)
    if 0 <= a < len(mask) and mask[a]:
        return a
    if cfg.invalid_action == "first_valid":
        return int(np.flatnonzero(mask)[0])
    what = "retire" if a == cfg.max_tasks else f"task {a}"
    raise InvalidActionError(f"{where}: action {a} ({what}) is masked; valid: {np.flatnonzero(mask).tolist()}")


def _penalty(c: np.ndarray, lam: np.ndarray, mu: float) -> np.ndarray:
    return c @ lam + 0.5 * mu * (c**2).sum(axis=-1)


class _Multipliers:
    """lambda per constraint and mu, set by the trainer for the dynamic penalty."""

    def __init__(self) -> None:
        self.lam = np.zeros(len(CONSTRAINTS))
        self.mu = 1.0

    def set_multipliers(self, lam: Sequence[float], mu: float) -> None:
        """Set lambda (one per constraint of ``CONSTRAINTS``) and mu."""
        lam = np.asarray(lam, dtype=float)
        if lam.shape != (len(CONSTRAINTS),) or not np.all(np.isfinite(lam)) or not math.isfinite(mu):
            raise ValueError(f"multipliers: expected {len(CONSTRAINTS)} finite lambdas and a finite mu, "
                             f"got {lam.tolist()}, {mu}")
        self.lam, self.mu = lam, float(mu)


# -- the single environment ------------------------------------------------------
class DispatchEnv(_Multipliers, gym.Env):
    """Event-driven dispatch of one instance (see the module docstring).

    Parameters
    ----------
    instances
        Instances to draw from at ``reset`` (uniformly, with ``self.np_random``);
        ``reset(options={"instance": ci})`` overrides.
    sampler
        Alternatively, ``rng -> CompiledInstance`` called at every reset.
    config
        The :class:`EnvConfig`.
    """

    metadata = {"render_modes": []}

    def __init__(self, instances: Sequence[CompiledInstance] | None = None,
                 sampler: Callable[[np.random.Generator], CompiledInstance] | None = None,
                 config: EnvConfig | None = None, **config_kwargs) -> None:
        _Multipliers.__init__(self)
        self.cfg = config if config is not None else EnvConfig(**config_kwargs)
        if not instances and sampler is None:
            from rl.sampling import sample_instance

            sampler = sample_instance
        self.instances = list(instances or [])
        self.sampler = sampler
        self.observation_space = observation_space(self.cfg)
        self.action_space = spaces.Discrete(self.cfg.max_tasks + 1)
        self._packs: dict[int, tuple[CompiledInstance, dict]] = {}
        self.ci: CompiledInstance | None = None

    def _pack(self, ci: CompiledInstance) -> dict:
        hit = self._packs.get(id(ci))
        if hit is None or hit[0] is not ci:
            hit = (ci, {k: np.asarray(v)[None] for k, v in pack(ci, self.cfg).items()})
            self._packs[id(ci)] = hit
        return hit[1]

    def _dyn(self) -> dict[str, np.ndarray]:
        M, N = self.cfg.max_agvs, self.cfg.max_tasks
        dyn = {"t_free": np.zeros(M), "loc": np.arange(M), "travelled": np.zeros(M), "ntask": np.zeros(M),
               "active": np.zeros(M, dtype=bool), "served": np.zeros(N, dtype=bool)}
        m = self.ci.num_agvs
        dyn["t_free"][:m] = self.t_free
        dyn["loc"][:m] = self.loc
        dyn["travelled"][:m] = self.travelled
        dyn["ntask"][:m] = [len(r) for r in self.routes]
        dyn["active"][:m] = self.active
        dyn["served"][:self.ci.num_tasks] = self.served
        out = {k: v[None] for k, v in dyn.items()}
        out["decider"] = np.array([self.decider])
        return out

    def _observe(self) -> tuple[dict, dict]:
        dyn = self._dyn()
        obs = _obs_row(observe(self.st, dyn, self.cfg), 0)
        self.mask = action_masks(self.st, dyn, self.cfg)[0]
        return obs, {"action_mask": self.mask.copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        ci = (options or {}).get("instance")
        if ci is None:
            if self.instances:
                ci = self.instances[int(self.np_random.integers(len(self.instances)))]
            else:
                ci = self.sampler(self.np_random)
        self.ci = ci
        self.st = self._pack(ci)
        m = ci.num_agvs
        self.t_free = ci.available_at.tolist()
        self.pos = ci.agv_start.tolist()  # key node, for serve
        self.loc = list(range(m))  # location index, for the observation
        self.travelled = [0.0] * m
        self.active = [True] * m
        self.served = [False] * ci.num_tasks
        self.routes: list[list[int]] = [[] for _ in range(m)]
        self.prev_f = 0.0
        self.prev_gplus = 0.0
        self.prev_over = [0.0] * m
        self.ep_return = 0.0
        self.collision = CollisionTracker(ci) if self.cfg.collisions else None
        self.decider = self._next_decider()
        return self._observe()

    def _next_decider(self) -> int:
        best = None
        for a in range(self.ci.num_agvs):
            if self.active[a] and (best is None or self.t_free[a] < self.t_free[best]):
                best = a
        return best  # type: ignore[return-value]

    def step(self, action):
        ci, cfg = self.ci, self.cfg
        if ci is None:
            raise RuntimeError("DispatchEnv.step called before reset")
        act = _resolve_action(action, self.mask, cfg, f"instance {ci.instance.name!r}")
        a = self.decider
        base = 0.0
        tard_c = 0.0
        if act == cfg.max_tasks:
            self.active[a] = False
        else:
            j = act
            start, _pe, _ds, comp, leg = serve(ci, a, self.t_free[a], self.pos[a], j)
            arrive = self.t_free[a] + ci.dist[self.pos[a], ci.pickup[j]] / ci.speed[a]
            self.t_free[a] = comp
            self.pos[a] = int(ci.delivery[j])
            self.loc[a] = cfg.max_agvs + j
            self.travelled[a] += leg
            self.served[j] = True
            self.routes[a].append(j)
            due = ci.due[j]
            base = TASK_REWARD + EARLY_REWARD * (max(0.0, due - comp) if math.isfinite(due) else 0.0)
            base += IDLE_REWARD * (start - arrive)
            if self.collision is not None:
                base += COLLISION_REWARD * self.collision.add(a, j, _pe, comp)
        done = all(self.served)
        ev = evaluate(ci, self.routes)
        con = ci.instance.constraints
        f_new = partial_objective(ci, ev)
        m = ev.metrics
        gap = balance_gap(m["makespan"], m["mean_agv_completion"], con.zeta)
        gplus = max(0.0, gap) if con.balance != "off" else 0.0
        over = range_overrun(ev.agv_distance, ci.max_distance).tolist()
        if act != cfg.max_tasks:
            tard_c = float(ev.tardiness[act]) if con.deadlines != "off" else 0.0
        S = float(self.st["scale"][0])
        c = np.array([max(0.0, gplus - self.prev_gplus) / S, tard_c / S,
                      max(0.0, over[a] - self.prev_over[a]) / S])
        rscale = float(self.st["rscale"][0])
        if cfg.reward_mode == "objective":
            reward = (self.prev_f - f_new) / rscale
        elif cfg.reward_mode == "terminal":
            reward = -ev.objective / rscale - cfg.hard_violation_cost * len(ev.violations) if done else 0.0
        elif cfg.reward_mode == "log_terminal":
            reward = -log_ratio(ev.objective, rscale) - cfg.hard_violation_cost * len(ev.violations) if done else 0.0
        else:
            reward = base / rscale
        if cfg.dynamic_penalty:
            reward -= float(_penalty(c, self.lam, self.mu))
        self.prev_f, self.prev_gplus, self.prev_over = f_new, gplus, over
        self.ep_return += reward
        if not done:
            self.decider = self._next_decider()
            obs, info = self._observe()
        else:
            obs, info = self._observe()  # the final state (the decider is the last one)
            info["episode"] = _episode_figures(ev, self.ep_return, float(self.st["rule_obj"][0]))
        info["violations"] = c
        if self.collision is not None:
            info["congestion"] = self.collision.congestion()
        return obs, float(reward), done, False, info


def _episode_figures(ev, ret: float, rule_obj: float) -> dict[str, float]:
    m = ev.metrics
    return {"return": ret, "objective": m["objective"], "rel_objective": m["objective"] / rule_obj,
            "makespan": m["makespan"], "mean_completion": m["mean_completion"], "penalty": m["penalty"],
            "mean_tardiness": m["mean_tardiness"], "valid": float(ev.is_valid),
            "violations": float(len(ev.violations))}


EPISODE_KEYS = ("return", "objective", "rel_objective", "makespan", "mean_completion", "penalty",
                "mean_tardiness", "valid", "violations")


# -- the batched environment -----------------------------------------------------
class DispatchVectorEnv(_Multipliers, VectorEnv):
    """``num_envs`` dispatch episodes stepped together in numpy (autoreset: ``SAME_STEP``).

    Parameters
    ----------
    instances
        The pool every slot draws its next instance from (uniformly, with the
        env's seeded generator); packed once at construction.
    num_envs
        Number of slots.
    config
        The :class:`EnvConfig` (the same as the single env's).
    final_evaluate
        Score every finished schedule with :func:`evaluate` (default). When
        False the batched twin's objective is used and ``final_info`` holds
        only ``return``, ``objective`` and ``rel_objective`` (others NaN);
        for throughput measurements.
    rewards
        Compute rewards and violations (default). When False (decoding a
        policy: :mod:`rl.decode`) the partial-plan objective and the rule
        schedule of each instance are skipped: rewards are 0,
        ``info["violations"]``, ``return`` and ``rel_objective`` NaN; the
        observations, masks, routes and the final ``evaluate`` objective are
        those of the default mode (tested). Needs ``final_evaluate``.

    ``step`` returns ``info["action_mask"]`` (B, max_tasks + 1) for the new
    observations, ``info["violations"]`` (B, 3) for the step just taken and,
    where episodes ended, ``info["final_info"]`` (arrays of :data:`EPISODE_KEYS`
    with a boolean mask ``info["_final_info"]``) and ``info["final_routes"]``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, instances: Sequence[CompiledInstance], num_envs: int,
                 config: EnvConfig | None = None, final_evaluate: bool = True, rewards: bool = True,
                 **config_kwargs) -> None:
        _Multipliers.__init__(self)
        self.final_evaluate = bool(final_evaluate)
        self.rewards = bool(rewards)
        if not (self.rewards or self.final_evaluate):
            raise ValueError("rewards=False needs final_evaluate=True (the objective comes from evaluate)")
        if not instances:
            raise ValueError("instances: the pool is empty")
        self.cfg = config if config is not None else EnvConfig(**config_kwargs)
        self.num_envs = int(num_envs)
        self.instances = list(instances)
        self.pool = stack([packed(ci, self.cfg, rule=self.rewards) for ci in self.instances])
        self._rng = np.random.default_rng()
        self.st: dict[str, np.ndarray] = {}
        self.dyn: dict[str, np.ndarray] = {}

    # The spaces are built when first read (gymnasium's batched spaces cost more than a decoding rollout).
    @cached_property
    def single_observation_space(self) -> spaces.Dict:
        return observation_space(self.cfg)

    @cached_property
    def single_action_space(self) -> spaces.Discrete:
        return spaces.Discrete(self.cfg.max_tasks + 1)

    @cached_property
    def observation_space(self) -> spaces.Dict:
        return batch_space(self.single_observation_space, self.num_envs)

    @cached_property
    def action_space(self) -> spaces.Space:
        return batch_space(self.single_action_space, self.num_envs)

    def _augment(self, rows: np.ndarray, aug: np.ndarray) -> None:
        """Augmentation ``aug`` of slots ``rows``: positions under symmetry ``aug % 8``
        (:func:`rl.features.transform_xy`) and, for ``aug >= 8``, the AGVs' tie order permuted
        (seeded by ``aug``): the same instance, other first decisions among equally free AGVs."""
        from rl.features import SYMMETRIES, transform_xy

        for r, g in zip(rows.tolist(), aug.tolist()):
            self.slot_aug[r] = g
            op = g % SYMMETRIES
            if op:
                self.st["loc_xy"][r] = transform_xy(self.st["loc_xy"][r], op)
                self.st["pick_xy"][r] = transform_xy(self.st["pick_xy"][r], op)
            if g >= SYMMETRIES:
                m = int(self.st["m"][r])
                self.st["prio"][r, :m] = np.random.default_rng(g).permutation(m)
        if self.cfg.features in ("v2", "v2r"):  # the static features of the loaded rows, once per episode
            from rl.features import static_features

            part = static_features({k: v[rows] for k, v in self.st.items()})
            for k, v in part.items():
                if k not in self._static:
                    self._static[k] = np.zeros((self.num_envs,) + v.shape[1:], dtype=v.dtype)
                self._static[k][rows] = v

    def _load(self, rows: np.ndarray, idx: np.ndarray, aug: np.ndarray | None = None) -> None:
        """Put instances ``idx`` of the pool into slots ``rows`` and reset their state."""
        M = self.cfg.max_agvs
        for k, v in self.pool.items():
            self.st[k][rows] = v[idx]
        self.slot_instance[rows] = idx
        self._augment(rows, np.zeros(len(rows), dtype=np.int64) if aug is None else aug)
        d = self.dyn
        d["t_free"][rows] = self.st["avail"][rows]
        d["loc"][rows] = np.arange(M)
        d["travelled"][rows] = 0.0
        d["ntask"][rows] = 0.0
        d["active"][rows] = np.arange(M)[None, :] < self.st["m"][rows][:, None]
        d["served"][rows] = False
        d["completion"][rows] = np.nan
        self.prev_f[rows] = 0.0
        self.prev_gplus[rows] = 0.0
        self.prev_over[rows] = 0.0
        self.ep_return[rows] = 0.0
        for r in rows.tolist():
            self.routes[r] = [[] for _ in range(M)]
        d["decider"][rows] = next_decider({"m": self.st["m"][rows], "prio": self.st["prio"][rows]},
                                          {"active": d["active"][rows], "t_free": d["t_free"][rows]}, self.cfg)

    def _draw(self, count: int) -> np.ndarray:
        return self._rng.integers(len(self.instances), size=count)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every slot; ``options={"instances": [index into the pool per slot]}`` picks them,
        ``options={"augment": [augmentation per slot]}`` augments them (see :meth:`_augment`;
        slots refilled by the autoreset are not augmented)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        B, M, N = self.num_envs, self.cfg.max_agvs, self.cfg.max_tasks
        self.st = {k: np.zeros((B,) + v.shape[1:], dtype=v.dtype) for k, v in self.pool.items()}
        self.dyn = {"t_free": np.zeros((B, M)), "loc": np.zeros((B, M), dtype=np.int64),
                    "travelled": np.zeros((B, M)), "ntask": np.zeros((B, M)),
                    "active": np.zeros((B, M), dtype=bool), "served": np.zeros((B, N), dtype=bool),
                    "completion": np.full((B, N), np.nan), "decider": np.zeros(B, dtype=np.int64)}
        self.prev_f, self.prev_gplus = np.zeros(B), np.zeros(B)
        self.prev_over = np.zeros((B, M))
        self.ep_return = np.zeros(B)
        self.routes: list[list[list[int]]] = [[] for _ in range(B)]
        self.slot_instance = np.zeros(B, dtype=np.int64)
        self.slot_aug = np.zeros(B, dtype=np.int64)
        self._static: dict[str, np.ndarray] = {}
        aug = (options or {}).get("augment")
        aug = None if aug is None else np.asarray(aug, dtype=np.int64)
        if aug is not None and (aug.shape != (B,) or aug.min() < 0):
            raise ValueError(f"options['augment']: expected {B} augmentation indices >= 0")
        idx = (options or {}).get("instances")
        idx = self._draw(B) if idx is None else np.asarray(idx, dtype=np.int64)
        if idx.shape != (B,) or idx.min() < 0 or idx.max() >= len(self.instances):
            raise ValueError(f"options['instances']: expected {B} indices into the pool of {len(self.instances)}")
        self._load(np.arange(B), idx, aug)
        return self._observe()

    def rule_actions(self) -> np.ndarray:
        """The shortest-distance-first rule's choice in every slot (``solvers.rule``): the pending
        task whose pickup is nearest to the decider (ties: earlier release, then lower index)."""
        st, d = self.st, self.dyn
        rows = np.arange(self.num_envs)
        near = st["dp"][rows, d["loc"][rows, d["decider"]]]  # (B, N)
        pending = self.mask[:, :-1]
        near = np.where(pending, near, np.inf)
        cand = pending & (near == near.min(axis=1, keepdims=True))
        return np.argmin(np.where(cand, st["release"], np.inf), axis=1)

    def _observe(self) -> tuple[dict, dict]:
        obs = observe(self.st, self.dyn, self.cfg, self._static or None)
        if self._static:
            obs.update({k: v.copy() for k, v in self._static.items()})  # callers may keep observations
        self.mask = action_masks(self.st, self.dyn, self.cfg)
        return obs, {"action_mask": self.mask.copy()}

    def step(self, actions):
        cfg, st, d = self.cfg, self.st, self.dyn
        B, M = self.num_envs, cfg.max_agvs
        acts = np.asarray(actions, dtype=np.int64).reshape(B)
        ok = (acts >= 0) & (acts <= cfg.max_tasks)
        ok[ok] = self.mask[np.flatnonzero(ok), acts[ok]]
        if not ok.all():
            if cfg.invalid_action == "first_valid":
                acts = np.where(ok, acts, np.argmax(self.mask, axis=1))
            else:
                r = int(np.flatnonzero(~ok)[0])
                _resolve_action(int(acts[r]), self.mask[r], cfg, f"slot {r}")
        rows = np.arange(B)
        a = d["decider"]
        retire = acts == cfg.max_tasks
        take = ~retire
        j = np.where(take, acts, 0)

        # Serve the chosen task: the recurrence of evaluator.serve, batched (hybrid_sched.batch_eval).
        start, arrive, comp, leg = serve_slots(st, d, rows, a, j)
        tr, ta, tj = rows[take], a[take], j[take]
        d["t_free"][tr, ta] = comp[take]
        d["loc"][tr, ta] = M + tj
        d["travelled"][tr, ta] += leg[take]
        d["ntask"][tr, ta] += 1
        d["served"][tr, tj] = True
        d["completion"][tr, tj] = comp[take]
        d["active"][rows[retire], a[retire]] = False
        for r, ag, jj in zip(tr.tolist(), ta.tolist(), tj.tolist()):
            self.routes[r][ag].append(jj)

        if self.rewards:
            f_new, gplus, over, tard = slot_partial_objective(st, d)
        else:
            f_new = np.full(B, np.nan)
        task_real = np.arange(cfg.max_tasks)[None, :] < st["n"][:, None]
        done = (d["served"] | ~task_real).all(axis=1)
        final_routes: list[Any] = [None] * B
        evs = {}
        for r in np.flatnonzero(done).tolist() if self.final_evaluate else ():
            ci = self.instances[int(self.slot_instance[r])]
            routes = tuple(tuple(x) for x in self.routes[r][:ci.num_agvs])
            evs[r] = evaluate(ci, routes)  # the one evaluator scores every finished schedule
            f_new[r] = evs[r].objective
            final_routes[r] = routes

        if not self.rewards:
            no_c = np.full((B, len(CONSTRAINTS)), np.nan)
            return self._finish_step(done, f_new, evs, final_routes, np.zeros(B), no_c)
        S = st["scale"]
        c = np.zeros((B, len(CONSTRAINTS)))
        c[:, 0] = np.maximum(0.0, gplus - self.prev_gplus) / S
        c[:, 1] = np.where(take, tard[rows, j], 0.0) * st["dl_on"] / S
        c[:, 2] = np.maximum(0.0, over[rows, a] - self.prev_over[rows, a]) / S
        if cfg.reward_mode == "objective":
            reward = (self.prev_f - f_new) / st["rscale"]
        elif cfg.reward_mode in ("terminal", "log_terminal"):
            if cfg.reward_mode == "terminal":
                reward = np.where(done, -f_new, 0.0) / st["rscale"]
            else:
                reward = np.where(done, -log_ratio(np.where(done, f_new, st["rscale"]), st["rscale"]), 0.0)
            if cfg.hard_violation_cost:
                broken = np.zeros(B)
                for r, ev in evs.items():
                    broken[r] = len(ev.violations)
                reward = reward - cfg.hard_violation_cost * broken
        else:
            due = st["due"][rows, j]
            early = np.where(np.isfinite(due), np.maximum(0.0, np.where(np.isfinite(due), due, 0.0) - comp), 0.0)
            base = TASK_REWARD + EARLY_REWARD * early + IDLE_REWARD * (start - arrive)
            reward = np.where(take, base, 0.0) / st["rscale"]
        if cfg.dynamic_penalty:
            reward = reward - _penalty(c, self.lam, self.mu)
        self.prev_f, self.prev_gplus, self.prev_over = f_new, gplus, over
        self.ep_return += reward
        return self._finish_step(done, f_new, evs, final_routes, reward, c)

    def _finish_step(self, done, f_new, evs, final_routes, reward, c):
        """Episode figures of the finished slots, their autoreset, the next deciders and observations."""
        cfg, st, d = self.cfg, self.st, self.dyn
        B = self.num_envs
        final = {k: np.full(B, np.nan) for k in EPISODE_KEYS}
        final["return"][done] = self.ep_return[done]
        final["objective"][done] = f_new[done]
        final["rel_objective"][done] = f_new[done] / st["rule_obj"][done]
        for r, ev in evs.items():
            for k, v in _episode_figures(ev, float(self.ep_return[r]), float(st["rule_obj"][r])).items():
                final[k][r] = v
        if not self.rewards:
            final["return"][:] = np.nan
        done_rows = np.flatnonzero(done)
        if len(done_rows):
            self._load(done_rows, self._draw(len(done_rows)))
        live = np.flatnonzero(~done)
        if len(live):
            d["decider"][live] = next_decider({"m": st["m"][live], "prio": st["prio"][live]},
                                              {"active": d["active"][live], "t_free": d["t_free"][live]}, cfg)
        obs, info = self._observe()
        info["violations"] = c
        if len(done_rows):
            info["final_info"] = final
            info["_final_info"] = done.copy()
            info["final_routes"] = final_routes
        return obs, reward.astype(np.float64), done, np.zeros(B, dtype=bool), info


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="rl.env:DispatchEnv")
