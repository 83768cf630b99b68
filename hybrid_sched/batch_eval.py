"""The batched twin of :func:`hybrid_sched.evaluator.evaluate`.

:func:`batch_evaluate` times a whole batch of plans at once, vectorised in
numpy over the batch: it loops over the positions of a giant tour, never over
plans. It mirrors the definitions of the evaluator operation for operation
(spec sections 3 and 4), so every figure equals the plain evaluator's; a test
(``tests/hybrid_sched/test_batch_eval.py``) holds objective, every metric and
the hard-violation count equal on random instances of every map form. Nothing
else re-derives the figures: change the evaluator, change this twin, and the
test says whether they still agree.

Representation of a batch of ``B`` plans (natural for a giant-tour GA):

``order``
    ``(B, n)`` int array; each row is a permutation of the ``n`` task indices
    (the giant tour).
``agv``
    ``(B, n)`` int array; ``agv[b, i]`` is the AGV that serves task
    ``order[b, i]``, or ``-1`` when that task is left unserved. AGV ``a``
    serves its tasks in the order they appear in the tour, so
    ``routes[a] = [order[b, i] for i in range(n) if agv[b, i] == a]``.

A giant tour split by ``m - 1`` cut points (the GA's chromosome) becomes this
form through :func:`labels_from_cuts`; a list of ``routes`` plans through
:func:`encode_routes`.

The RL vector environment (:class:`rl.env.DispatchVectorEnv`) steps many
instances at once, one padded slot each; :func:`serve_slots` (one step of the
recurrence, :func:`hybrid_sched.evaluator.serve` per slot) and
:func:`slot_partial_objective` (the objective of each slot's partial plan
without the unserved-task term) are the same twin in that layout
(``tests/hybrid_sched/test_batch_eval.py`` holds them equal to the evaluator
on random partial plans).

Benchmark (throughput against the plain evaluator on a 50-task instance)::

    python -m hybrid_sched.batch_eval --bench
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import HARD_TOLERANCE, balance_gap, range_overrun, tardiness
from hybrid_sched.schema import METRIC_NAMES  # the figures of spec section 4, one array each

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchEvaluation:
    """Every figure of a batch of plans, one entry per plan.

    Attributes
    ----------
    makespan, mean_agv_completion, balance_ratio, mean_completion, mean_tardiness
        ``(B,)`` float arrays, equal to the evaluator's ``metrics`` of the same names.
    tardiness_penalty, distance, penalty, objective
        ``(B,)`` float arrays, equal to the evaluator's ``metrics`` of the same names.
    throughput_per_hour
        ``(B,)``; NaN where the evaluator reports None (makespan 0).
    num_violations
        ``(B,)`` int: length of the evaluator's ``violations`` (hard balance,
        hard deadlines, unserved tasks).
    hard_violation
        ``(B,)`` float: sum of the amounts of the hard balance and hard
        deadline violations (0 when none), for ranking infeasible plans.
    num_unserved
        ``(B,)`` int: tasks in no route.
    completion
        ``(B, n)`` completion time per task index (NaN when unserved).
    agv_finish, agv_distance
        ``(B, m)``: ``T_a`` and the length travelled per AGV.
    """

    makespan: np.ndarray
    mean_agv_completion: np.ndarray
    balance_ratio: np.ndarray
    mean_completion: np.ndarray
    mean_tardiness: np.ndarray
    tardiness_penalty: np.ndarray
    distance: np.ndarray
    penalty: np.ndarray
    objective: np.ndarray
    throughput_per_hour: np.ndarray
    num_violations: np.ndarray
    hard_violation: np.ndarray
    num_unserved: np.ndarray
    completion: np.ndarray
    agv_finish: np.ndarray
    agv_distance: np.ndarray

    @property
    def is_valid(self) -> np.ndarray:
        """``(B,)`` bool: every task served and no hard constraint broken."""
        return self.num_violations == 0

    def metrics(self, b: int) -> dict[str, float | None]:
        """The figures of plan ``b`` as the evaluator's ``metrics`` dict."""
        out: dict[str, float | None] = {name: float(getattr(self, name)[b]) for name in METRIC_NAMES}
        if math.isnan(out["throughput_per_hour"]):  # type: ignore[arg-type]
            out["throughput_per_hour"] = None
        return out


def labels_from_cuts(cuts: np.ndarray, num_tasks: int) -> np.ndarray:
    """AGV of every tour position for a giant tour split by cut points.

    Parameters
    ----------
    cuts
        ``(B, m - 1)`` int array, each row sorted, values in ``[0, n]``: AGV
        ``a`` serves tour positions ``cuts[a - 1] <= i < cuts[a]`` (with
        ``cuts[-1] = 0`` and ``cuts[m - 1] = n``).
    num_tasks
        ``n``.

    Returns
    -------
    numpy.ndarray
        ``(B, n)`` int array of AGV indices, the ``agv`` of :func:`batch_evaluate`.
    """
    cuts = np.asarray(cuts)
    positions = np.arange(num_tasks)
    return (cuts[:, None, :] <= positions[None, :, None]).sum(axis=2)


def encode_routes(ci: CompiledInstance,
                  routes_batch: Sequence[Sequence[Sequence[int]]]) -> tuple[np.ndarray, np.ndarray]:
    """Turn plans given as ``routes`` (as for :func:`evaluate`) into ``(order, agv)``.

    Unserved tasks go to the end of the tour with AGV ``-1``.

    Raises
    ------
    ValueError
        When a plan has the wrong number of routes, an index out of range or
        a task twice.
    """
    n, m = ci.num_tasks, ci.num_agvs
    order = np.empty((len(routes_batch), n), dtype=np.int64)
    agv = np.empty((len(routes_batch), n), dtype=np.int64)
    for b, routes in enumerate(routes_batch):
        if len(routes) != m:
            raise ValueError(f"routes_batch[{b}]: {len(routes)} routes, expected one per AGV ({m})")
        seen = np.zeros(n, dtype=bool)
        i = 0
        for a, route in enumerate(routes):
            for t in route:
                t = int(t)
                if not 0 <= t < n:
                    raise ValueError(f"routes_batch[{b}][{a}]: task index {t} out of range")
                if seen[t]:
                    raise ValueError(f"routes_batch[{b}][{a}]: task {ci.instance.tasks[t].id!r} appears twice")
                seen[t] = True
                order[b, i], agv[b, i] = t, a
                i += 1
        for t in np.flatnonzero(~seen).tolist():
            order[b, i], agv[b, i] = t, -1
            i += 1
    return order, agv


def decode_plan(order: np.ndarray, agv: np.ndarray, num_agvs: int) -> tuple[tuple[int, ...], ...]:
    """The ``routes`` (as for :func:`evaluate`) of one plan ``(order[b], agv[b])``."""
    routes: list[list[int]] = [[] for _ in range(num_agvs)]
    for t, a in zip(np.asarray(order).tolist(), np.asarray(agv).tolist()):
        if a >= 0:
            routes[a].append(t)
    return tuple(tuple(r) for r in routes)


def _check_batch(ci: CompiledInstance, order: np.ndarray, agv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, m = ci.num_tasks, ci.num_agvs
    order = np.asarray(order)
    agv = np.asarray(agv)
    if order.ndim != 2 or order.shape[1] != n:
        raise ValueError(f"order: expected shape (B, {n}), got {order.shape}")
    if agv.shape != order.shape:
        raise ValueError(f"agv: expected shape {order.shape} like order, got {agv.shape}")
    if not np.issubdtype(order.dtype, np.integer) or not np.issubdtype(agv.dtype, np.integer):
        raise ValueError("order, agv: expected integer arrays")
    if order.size:
        if not (np.sort(order, axis=1) == np.arange(n)).all():
            bad = int(np.flatnonzero(~(np.sort(order, axis=1) == np.arange(n)).all(axis=1))[0])
            raise ValueError(f"order[{bad}]: not a permutation of the {n} task indices")
        if agv.min() < -1 or agv.max() >= m:
            bad = int(np.flatnonzero(((agv < -1) | (agv >= m)).any(axis=1))[0])
            raise ValueError(f"agv[{bad}]: AGV index outside -1..{m - 1}")
    return order, agv


def batch_evaluate(ci: CompiledInstance, order: np.ndarray, agv: np.ndarray) -> BatchEvaluation:
    """Time a batch of plans and compute every figure of spec section 4.

    Parameters
    ----------
    ci
        The compiled instance.
    order
        ``(B, n)`` giant tours (permutations of the task indices).
    agv
        ``(B, n)`` AGV of each tour position, ``-1`` for an unserved task.

    Returns
    -------
    BatchEvaluation
        Figures equal to those of :func:`hybrid_sched.evaluator.evaluate` on
        each decoded plan (:func:`decode_plan`).
    """
    order, agv = _check_batch(ci, order, agv)
    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n, m = ci.num_tasks, ci.num_agvs
    B = order.shape[0]
    dist = ci.dist
    rows = np.arange(B)

    # State per plan and AGV, flattened to index b * (m + 1) + a; lane m is a
    # scratch AGV that "serves" the unserved tasks, so the loop needs no masks.
    # Everything that does not depend on the state is gathered before the
    # loop; the arithmetic is evaluator.serve's, operation for operation.
    width = m + 1
    num_keys = dist.shape[0]
    dist_flat = np.ascontiguousarray(dist, dtype=float).ravel()
    lane = np.where(agv < 0, m, agv)
    flat = rows[:, None] * width + lane
    speed = np.append(ci.speed, 1.0)[lane]
    t_state = np.tile(np.append(ci.available_at, 0.0), B)
    pos_state = np.tile(np.append(ci.agv_start, ci.agv_start[0]), B) * num_keys  # row offset into dist_flat
    travelled = np.zeros(B * width)
    used = np.zeros(B * width, dtype=bool)
    used[flat.ravel()] = True
    # Per-position arrays are stored position-major, (n, B), so that row i is contiguous.
    tour = order.T
    speed_t = np.ascontiguousarray(speed.T)
    flat_t = np.ascontiguousarray(flat.T)
    pickup = ci.pickup[tour]
    delivery = ci.delivery[tour]
    loaded = dist[pickup, delivery]
    loaded_time = loaded / speed_t
    release = ci.release[tour]
    psvc = ci.pickup_service[tour]
    dsvc = ci.delivery_service[tour]
    delivery_row = delivery * num_keys
    done_at = np.empty((n, B))

    # Spec section 3, one tour position at a time.
    for i in range(n):
        f = flat_t[i]
        empty = dist_flat[pos_state[f] + pickup[i]]
        arrive = t_state[f] + empty / speed_t[i]
        start = np.maximum(arrive, release[i])
        done = ((start + psvc[i]) + loaded_time[i]) + dsvc[i]
        done_at[i] = done
        t_state[f] = done
        pos_state[f] = delivery_row[i]
        travelled[f] += empty + loaded[i]

    t_state = t_state.reshape(B, width)
    pos_state = (pos_state // num_keys).reshape(B, width)
    travelled = travelled.reshape(B, width)
    used = used.reshape(B, width)
    completion = np.empty((B, n))
    np.put_along_axis(completion, order, done_at.T, axis=1)

    served_mask = agv >= 0
    served = np.zeros((B, n), dtype=bool)
    np.put_along_axis(served, order, served_mask, axis=1)
    completion[~served] = np.nan
    finish = t_state[:, :m]
    agv_dist = travelled[:, :m]
    if con.return_to_start:
        back = dist[pos_state[:, :m], ci.agv_start[None, :]]
        back = np.where(used[:, :m], back, 0.0)
        agv_dist = np.where(used[:, :m], agv_dist + back, agv_dist)
        finish = np.where(used[:, :m], finish + back / ci.speed[None, :], finish)

    num_served = served.sum(axis=1)
    t_max = finish.max(axis=1)
    t_sum = np.zeros(B)
    dist_sum = np.zeros(B)
    for a in range(m):  # sequential, like the evaluator's sum()
        t_sum = t_sum + finish[:, a]
        dist_sum = dist_sum + agv_dist[:, a]
    t_avg = t_sum / m
    # T_max / T_avg as T_max * m / sum(T_a): T_avg itself can underflow to 0 for subnormal times.
    balance_ratio = np.divide(t_max * m, t_sum, out=np.ones(B), where=t_sum > 0)

    all_served = bool(served.all())
    if all_served:
        mean_completion = completion.mean(axis=1) if n else np.zeros(B)
    else:
        safe = np.where(served, completion, 0.0)
        mean_completion = np.divide(safe.sum(axis=1), num_served, out=np.zeros(B), where=num_served > 0)

    due = ci.due
    tard = tardiness(completion, due[None, :])
    mean_tardiness = tard.mean(axis=1) if n else np.zeros(B)
    if con.deadlines == "off":
        tardiness_penalty = np.zeros(B)
    else:
        positive = tard > 0
        priced = np.zeros((B, n))
        w = np.broadcast_to(ci.weight[None, :], (B, n))
        priced[positive] = obj.alpha * w[positive] * tard[positive] ** obj.k
        tardiness_penalty = priced.sum(axis=1)

    # Penalty degree P (spec section 4), terms added in the evaluator's order.
    penalty = np.zeros(B)
    g_balance = balance_gap(t_max, t_avg, con.zeta)
    if con.balance == "soft":
        over_b = g_balance > 0
        penalty[over_b] = penalty[over_b] + g_balance[over_b] ** con.a
    for a in range(m):
        over = agv_dist[:, a] - ci.max_distance[a]
        hit = over > 0
        if hit.any():
            penalty[hit] = penalty[hit] + over[hit] ** con.a
    unserved = n - num_served
    hit = unserved > 0
    if hit.any():
        penalty[hit] = penalty[hit] + unserved[hit].astype(float) ** con.b

    objective = (
        obj.makespan * t_max
        + obj.mean_completion * mean_completion
        + obj.distance * dist_sum
        + tardiness_penalty
        + con.mu * penalty
    )
    seconds = t_max * ci.seconds_per_time_unit  # per second of T_max, as the evaluator (hours underflow)
    with np.errstate(divide="ignore", over="ignore"):
        throughput = np.divide(num_served * 3600.0, seconds, out=np.full(B, np.nan), where=seconds > 0)
    throughput[~np.isfinite(throughput)] = np.nan  # null, as the evaluator: T_max 0 or rate overflowing

    # Hard violations, with the evaluator's tolerances.
    num_violations = unserved.astype(np.int64)
    hard_violation = np.zeros(B)
    if con.balance == "hard":
        broken = g_balance > HARD_TOLERANCE * np.maximum(1.0, t_max)
        num_violations = num_violations + broken
        hard_violation = hard_violation + np.where(broken, g_balance, 0.0)
    if con.deadlines == "hard":
        broken = tard > HARD_TOLERANCE * np.maximum(1.0, due)[None, :]
        num_violations = num_violations + broken.sum(axis=1)
        hard_violation = hard_violation + np.where(broken, tard, 0.0).sum(axis=1)

    return BatchEvaluation(
        makespan=t_max,
        mean_agv_completion=t_avg,
        balance_ratio=balance_ratio,
        mean_completion=mean_completion,
        mean_tardiness=mean_tardiness,
        tardiness_penalty=tardiness_penalty,
        distance=dist_sum,
        penalty=penalty,
        objective=objective,
        throughput_per_hour=throughput,
        num_violations=num_violations,
        hard_violation=hard_violation,
        num_unserved=unserved,
        completion=completion,
        agv_finish=finish,
        agv_distance=agv_dist,
    )


def plan_keys(be: BatchEvaluation) -> list[tuple[int, float]]:
    """:func:`hybrid_sched.evaluator.plan_key` of every plan of the batch (same ranking, same figures)."""
    return list(zip(be.num_violations.tolist(), be.objective.tolist()))


def batch_objective(ci: CompiledInstance, order: np.ndarray, agv: np.ndarray) -> np.ndarray:
    """``(B,)`` objectives of a batch of plans (see :func:`batch_evaluate`)."""
    return batch_evaluate(ci, order, agv).objective


# -- the vector environment's slots ----------------------------------------------
# A slot holds one padded instance: static arrays ``st`` (rl.env.pack, stacked
# along the batch axis) and the dynamic state ``dyn`` (per AGV: ``t_free``,
# ``loc``, ``travelled``, ``ntask``; per task: ``served``, ``completion``).


def leg_completion(t_free, empty, speed, release, ps, loaded, ds):
    """Completion of a task that an AGV free at ``t_free`` reaches after an ``empty`` leg (arrays broadcast).

    The recurrence of :func:`hybrid_sched.evaluator.serve` with the same floating-point operations in the
    same order, as :func:`serve_slots` uses it.
    """
    arrive = t_free + empty / speed
    start = np.where(arrive > release, arrive, release)
    return start + ps + loaded / speed + ds


def serve_slots(st: dict, dyn: dict, rows: np.ndarray, agv: np.ndarray, task: np.ndarray):
    """Timing of task ``task[i]`` by AGV ``agv[i]`` in slot ``rows[i]``.

    The recurrence of :func:`hybrid_sched.evaluator.serve`, with the same
    floating-point operations in the same order.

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
    completion = leg_completion(dyn["t_free"][rows, agv], empty, speed, release, st["ps"][rows, task], loaded,
                                st["ds"][rows, task])
    return start, arrive, completion, empty + loaded


def slot_partial_objective(st: dict, dyn: dict):
    """Objective of every slot's partial plan, without the unserved-task term (spec section 4).

    Equal to :func:`hybrid_sched.evaluator.partial_objective` of ``evaluate``
    on each slot's routes so far.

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
    tard = tardiness(np.where(served, comp, np.nan), st["due"])
    k = st["k"][:, None]
    j_pen = np.where(tard > 0, st["alpha"][:, None] * st["weight"] * np.where(tard > 0, tard, 1.0) ** k, 0.0)
    j_pen = j_pen.sum(axis=1) * st["dl_on"]

    gplus = np.maximum(0.0, balance_gap(t_max, t_avg, st["zeta"]))
    a = st["a"]
    penalty = np.where(st["bal_on"] > 0, gplus, 0.0) ** a
    penalty = np.where(st["bal_on"] > 0, penalty, 0.0)
    over = np.where(agv_real, range_overrun(dist_a, st["maxd"]), 0.0)
    penalty = penalty + np.where(over > 0, np.where(over > 0, over, 1.0) ** a[:, None], 0.0).sum(axis=1)
    f = (st["w_mk"] * t_max + st["w_mc"] * mean_c + st["w_d"] * dist_a.sum(axis=1) + j_pen + st["mu"] * penalty)
    gplus_tracked = np.where(st["bal_track"] > 0, gplus, 0.0)
    return f, gplus_tracked, over, tard


# -- benchmark -----------------------------------------------------------------


def _bench_instance(num_tasks: int, seed: int) -> CompiledInstance:
    """The paper's scenario (:func:`hybrid_sched.generate.paper_config`, 5 AGVs) with ``num_tasks`` tasks."""
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.generate import generate_instance, paper_config
    from hybrid_sched.instance import parse_instance

    doc = generate_instance(paper_config(num_tasks=num_tasks, seed=seed))
    return compile_instance(parse_instance(doc, "<bench>"))


def bench(num_tasks: int = 50, batch: int = 50, seconds: float = 2.0, seed: int = 0) -> dict:
    """Evaluations per second of :func:`evaluate` and :func:`batch_evaluate` on random plans.

    The plans are random tours with a random AGV per task (every task served)
    on the paper's scenario with ``num_tasks`` tasks; the batched form times
    all ``batch`` plans per call, the plain one each plan alone.
    """
    from hybrid_sched.evaluator import evaluate

    ci = _bench_instance(num_tasks, seed)
    num_agvs = ci.num_agvs
    rng = np.random.default_rng(seed)
    order = np.argsort(rng.random((batch, num_tasks)), axis=1)
    agv = rng.integers(0, num_agvs, size=(batch, num_tasks))
    plans = [decode_plan(order[b], agv[b], num_agvs) for b in range(batch)]

    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for routes in plans:
            evaluate(ci, routes)
        count += batch
    plain_rate = count / (time.perf_counter() - t0)

    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        batch_evaluate(ci, order, agv)
        count += batch
    batch_rate = count / (time.perf_counter() - t0)
    return {"instance": ci.instance.name, "num_tasks": num_tasks, "num_agvs": num_agvs, "batch": batch,
            "plain_evals_per_s": plain_rate, "batch_evals_per_s": batch_rate, "ratio": batch_rate / plain_rate}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hybrid_sched.batch_eval --bench``: print both throughputs and their ratio."""
    parser = argparse.ArgumentParser(prog="python -m hybrid_sched.batch_eval", description=__doc__.splitlines()[0])
    parser.add_argument("--bench", action="store_true", help="measure evaluations per second")
    parser.add_argument("--tasks", type=int, default=50)
    parser.add_argument("--batch", type=int, nargs="+", default=[50, 1000], help="batch sizes to time")
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not args.bench:
        parser.print_help(sys.stderr)
        return 2
    for b in args.batch:
        r = bench(args.tasks, b, args.seconds, args.seed)
        print(f"{r['instance']}  batch={r['batch']:5d}  plain {r['plain_evals_per_s']:10.0f} evals/s  "
              f"batched {r['batch_evals_per_s']:10.0f} evals/s  ratio {r['ratio']:6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
