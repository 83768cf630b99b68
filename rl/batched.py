"""Batched (numpy) twins of the evaluator's recurrence, for the vector environment.

:func:`serve` is :func:`hybrid_sched.evaluator.serve` over a batch of slots,
with the same floating-point operations in the same order, and
:func:`partial_objective` is the evaluator's objective of a partial plan
without the unserved-task term (spec section 4). ``tests/rl/test_rl_env.py``
holds both equal to :func:`hybrid_sched.evaluator.evaluate` on random plans.
Finished schedules are always scored by ``evaluate`` itself; these twins only
shape the intermediate rewards of the vector environment. They belong next
to the evaluator and should move there when its owner adds a batched form.
"""

from __future__ import annotations

import numpy as np


def serve(st: dict, dyn: dict, rows: np.ndarray, agv: np.ndarray, task: np.ndarray):
    """Timing of task ``task[i]`` by AGV ``agv[i]`` in slot ``rows[i]``.

    Returns
    -------
    tuple of arrays
        ``(pickup_start, arrive_at_pickup, completion, distance)``.
    """
    speed = st["speed"][rows, agv]
    empty = st["dp"][rows, dyn["loc"][rows, agv], task]
    loaded = st["loaded"][rows, task]
    arrive = dyn["t_free"][rows, agv] + empty / speed
    release = st["release"][rows, task]
    start = np.where(arrive > release, arrive, release)
    pickup_end = start + st["ps"][rows, task]
    delivery_start = pickup_end + loaded / speed
    completion = delivery_start + st["ds"][rows, task]
    return start, arrive, completion, empty + loaded


def partial_objective(st: dict, dyn: dict):
    """Objective of every slot's partial plan, without the unserved-task term.

    Returns
    -------
    tuple of arrays
        ``F`` (B,), the positive balance gap ``max(0, T_max - zeta T_avg)``
        (B,; 0 with balance off), the range overrun per AGV (B, M) and the
        tardiness per task (B, N; 0 for unserved tasks).
    """
    M = dyn["t_free"].shape[1]
    B = dyn["t_free"].shape[0]
    agv_real = np.arange(M)[None, :] < st["m"][:, None]
    has_route = dyn["ntask"] > 0
    back_own = st["dback"][np.arange(B)[:, None], dyn["loc"], np.arange(M)[None, :]]  # loc of a -> start of a
    ret = has_route & (st["rts"][:, None] > 0)
    finish = np.where(ret, dyn["t_free"] + back_own / st["speed"], dyn["t_free"])
    finish = np.where(agv_real, finish, -np.inf)
    dist_a = np.where(ret, dyn["travelled"] + back_own, dyn["travelled"])
    dist_a = np.where(agv_real, dist_a, 0.0)
    t_max = finish.max(axis=1)
    t_avg = np.where(agv_real, finish, 0.0).sum(axis=1) / st["m"]

    comp = dyn["completion"]
    served = dyn["served"]
    num_served = served.sum(axis=1)
    mean_c = np.where(num_served > 0, np.where(served, comp, 0.0).sum(axis=1) / np.maximum(num_served, 1), 0.0)
    due = st["due"]
    has_due = served & np.isfinite(due)
    tard = np.where(has_due, np.maximum(0.0, np.where(has_due, comp, 0.0) - np.where(has_due, due, 0.0)), 0.0)
    k = st["k"][:, None]
    j_pen = np.where(tard > 0, st["alpha"][:, None] * st["weight"] * np.where(tard > 0, tard, 1.0) ** k, 0.0)
    j_pen = j_pen.sum(axis=1) * st["dl_on"]

    g = t_max - st["zeta"] * t_avg
    gplus = np.maximum(0.0, g)
    a = st["a"]
    penalty = np.where(st["bal_on"] > 0, gplus, 0.0) ** a
    penalty = np.where(st["bal_on"] > 0, penalty, 0.0)
    over = np.where(agv_real, np.maximum(0.0, dist_a - st["maxd"]), 0.0)
    penalty = penalty + np.where(over > 0, np.where(over > 0, over, 1.0) ** a[:, None], 0.0).sum(axis=1)
    f = (st["w_mk"] * t_max + st["w_mc"] * mean_c + st["w_d"] * dist_a.sum(axis=1) + j_pen + st["mu"] * penalty)
    gplus_tracked = np.where(st["bal_track"] > 0, gplus, 0.0)
    return f, gplus_tracked, over, tard
