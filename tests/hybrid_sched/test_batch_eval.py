"""The batched evaluator is the plain evaluator's twin: same figures, plan by plan."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hybrid_sched.batch_eval import (
    METRIC_NAMES,
    batch_evaluate,
    batch_objective,
    decode_plan,
    encode_routes,
    labels_from_cuts,
    plan_keys,
)
from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate, is_better, plan_key
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import parse_instance

REL = 1e-9

# Every mode of balance and deadlines, integer and non-integer k, with and
# without the return leg, ranges and heterogeneous fleets.
SETTINGS = [
    dict(balance="soft", deadlines="soft", k=1.0, return_to_start=False),
    dict(balance="hard", deadlines="hard", k=1.7, return_to_start=True, max_distance=60.0),
    dict(balance="off", deadlines="off", k=2.0, return_to_start=False, max_distance=25.0),
    dict(balance="soft", deadlines="hard", k=2.5, return_to_start=True, speed=(0.5, 2.0), available_at=(0.0, 30.0)),
    dict(balance="hard", deadlines="soft", k=1.3, return_to_start=False, speed=(0.7, 1.6), max_distance=40.0,
         w_mean_completion=0.4, w_distance=0.3, zeta=1.05, a=2.0, b=1.5),
    dict(balance="off", deadlines="soft", k=3.0, return_to_start=True, available_at=(5.0, 15.0),
         w_makespan=0.0, w_mean_completion=1.0, mu=7.5),
]


def _generated(map_kind: str, setting_idx: int):
    s = dict(SETTINGS[setting_idx])
    seed = 100 * setting_idx + len(map_kind)
    rng = np.random.default_rng(seed)
    cfg = GeneratorConfig(map=map_kind, num_tasks=int(rng.integers(4, 10)), num_agvs=int(rng.integers(1, 5)),
                          seed=seed, rows=9, cols=9, num_nodes=10, extent=40.0, one_way=0.3,
                          tightness=(1.0, 3.0), **s)
    return compile_instance(parse_instance(generate_instance(cfg), f"<{map_kind}-{setting_idx}>"))


def _random_plans(ci, rng: np.random.Generator, count: int, unserved: bool):
    n, m = ci.num_tasks, ci.num_agvs
    order = np.argsort(rng.random((count, n)), axis=1)
    agv = rng.integers(-1 if unserved else 0, m, size=(count, n))
    return order, agv


def _assert_same(ci, order, agv):
    be = batch_evaluate(ci, order, agv)
    for b in range(order.shape[0]):
        ev = evaluate(ci, decode_plan(order[b], agv[b], ci.num_agvs))
        got = be.metrics(b)
        assert set(got) == set(ev.metrics) == set(METRIC_NAMES)
        for name, want in ev.metrics.items():
            if want is None:
                assert got[name] is None, name
            else:
                assert got[name] == pytest.approx(want, rel=REL, abs=1e-12), (name, b)
        assert be.num_violations[b] == len(ev.violations)
        assert bool(be.is_valid[b]) == ev.is_valid
        assert be.num_unserved[b] == ev.num_unserved
        hard = sum(v.amount for v in ev.violations if v.constraint in ("balance", "deadline"))
        assert be.hard_violation[b] == pytest.approx(hard, rel=REL, abs=1e-12)
        np.testing.assert_allclose(be.completion[b], ev.completion, rtol=REL, equal_nan=True)
        np.testing.assert_allclose(be.agv_finish[b], ev.agv_finish, rtol=REL)
        np.testing.assert_allclose(be.agv_distance[b], ev.agv_distance, rtol=REL)
    return be


@pytest.mark.parametrize("setting_idx", range(len(SETTINGS)))
@pytest.mark.parametrize("map_kind", ["warehouse", "graph", "euclidean"])
def test_batch_equals_plain_on_generated_instances(map_kind, setting_idx):
    """Objective, every metric, violation count and timetable equal the evaluator's on random plans."""
    ci = _generated(map_kind, setting_idx)
    rng = np.random.default_rng(setting_idx)
    _assert_same(ci, *_random_plans(ci, rng, 40, unserved=False))
    _assert_same(ci, *_random_plans(ci, rng, 40, unserved=True))


def test_generated_cases_exercise_every_branch():
    """The random cases above really hit hard violations, soft penalties, tardiness and unserved tasks."""
    seen = {"hard_balance": False, "hard_deadline": False, "soft_penalty": False, "tardiness": False,
            "valid": False}
    for map_kind, idx in itertools.product(["warehouse", "graph", "euclidean"], range(len(SETTINGS))):
        ci = _generated(map_kind, idx)
        con = ci.instance.constraints
        be = batch_evaluate(ci, *_random_plans(ci, np.random.default_rng(idx), 40, unserved=False))
        hard = be.hard_violation > 0
        seen["hard_balance"] |= bool(con.balance == "hard" and con.deadlines != "hard" and hard.any())
        seen["hard_deadline"] |= bool(con.deadlines == "hard" and hard.any())
        seen["soft_penalty"] |= bool((be.penalty > 0).any())
        seen["tardiness"] |= bool((be.tardiness_penalty > 0).any())
        seen["valid"] |= bool(be.is_valid.any())
    assert all(seen.values()), seen


def _tiny(map_: dict, agvs: list, tasks: list, **constraints) -> dict:
    return {
        "format": "hybrid-sched/instance@1", "name": "tiny", "map": map_, "agvs": agvs, "tasks": tasks,
        "objective": {"makespan": 1.0, "mean_completion": 0.2, "distance": 0.1, "tardiness": {"alpha": 1.5, "k": 1.5}},
        "constraints": {"zeta": 1.2, **constraints},
    }


GRAPH = {"nodes": [{"id": "A", "x": 0, "y": 0}, {"id": "B", "x": 3, "y": 0}, {"id": "C", "x": 3, "y": 4}],
         "edges": [{"from": "A", "to": "B"}, {"from": "B", "to": "C", "bidirectional": False},
                   {"from": "C", "to": "A", "length": 7.5, "bidirectional": False}]}

HAND_MADE = {
    # makespan 0: every task at the depot with no service (throughput None, balance ratio 1)
    "zero-makespan": _tiny({"grid": ["..", ".."]}, [{"id": "a", "start": "r0c0"}, {"id": "b", "start": "r1c1"}],
                           [{"id": "t0", "pickup": "r0c0", "delivery": "r0c0"},
                            {"id": "t1", "pickup": "r1c1", "delivery": "r1c1"}], return_to_start=True),
    # one-way edges, an AGV available late, pickup equal to delivery, a range that is exceeded
    "one-way-graph": _tiny(GRAPH, [{"id": "a", "start": "A", "max_distance": 9.0},
                                   {"id": "b", "start": "C", "speed": 2.5, "available_at": 12.0}],
                           [{"id": "t0", "pickup": "B", "delivery": "A", "due": 10.0, "pickup_service": 1.0},
                            {"id": "t1", "pickup": "C", "delivery": "C", "release": 3.0, "due": 5.0},
                            {"id": "t2", "pickup": "A", "delivery": "C", "release": 1.0, "weight": 2.5,
                             "delivery_service": 0.5}],
                           balance="soft", deadlines="hard", return_to_start=True),
    "euclid-hard-balance": _tiny({"metric": "euclidean", "nodes": [{"id": "p", "x": 0, "y": 0},
                                                                  {"id": "q", "x": 5, "y": 1},
                                                                  {"id": "r", "x": -2, "y": 6}]},
                                 [{"id": "a", "start": "p"}, {"id": "b", "start": "q", "speed": 0.8},
                                  {"id": "c", "start": "r", "available_at": 2.0}],
                                 [{"id": f"t{i}", "pickup": "pqr"[i % 3], "delivery": "pqr"[(i + 1) % 3],
                                   "release": float(i), "due": 6.0 + i} for i in range(4)],
                                 balance="hard", deadlines="off"),
}


@pytest.mark.parametrize("name", sorted(HAND_MADE))
def test_batch_equals_plain_on_every_plan_of_hand_made_instances(name):
    """Every plan (every tour, every AGV or none per task) of small hand-made instances agrees."""
    ci = compile_instance(parse_instance(HAND_MADE[name], name))
    n, m = ci.num_tasks, ci.num_agvs
    tours = np.array(list(itertools.permutations(range(n))))
    labels = np.array(list(itertools.product(range(-1, m), repeat=n)))
    order = np.repeat(tours, len(labels), axis=0)
    agv = np.tile(labels, (len(tours), 1))
    be = _assert_same(ci, order, agv)
    np.testing.assert_array_equal(batch_objective(ci, order, agv), be.objective)


def test_zero_makespan_figures():
    """With makespan 0 the throughput is None and the balance ratio 1, as in the evaluator."""
    ci = compile_instance(parse_instance(HAND_MADE["zero-makespan"], "zero"))
    be = batch_evaluate(ci, np.array([[0, 1]]), np.array([[0, 1]]))
    assert be.metrics(0)["throughput_per_hour"] is None
    assert be.metrics(0)["balance_ratio"] == 1.0


@pytest.mark.parametrize("setting_idx", [1, 4])  # hard balance / hard deadlines and unserved tasks
def test_one_ranking_rule(setting_idx):
    """plan_keys of the batch are plan_key of each plan; is_better puts fewer violations first, then the objective."""
    ci = _generated("euclidean", setting_idx)
    rng = np.random.default_rng(setting_idx)
    order, agv = _random_plans(ci, rng, 40, unserved=True)
    keys = plan_keys(batch_evaluate(ci, order, agv))
    evs = [evaluate(ci, decode_plan(order[b], agv[b], ci.num_agvs)) for b in range(40)]
    for key, ev in zip(keys, evs):
        assert key[0] == plan_key(ev)[0] and key[1] == pytest.approx(plan_key(ev)[1], rel=REL)
    assert len({len(ev.violations) for ev in evs}) >= 3
    for a in evs:
        for b in evs:
            if len(a.violations) < len(b.violations):  # fewer violations first, whatever the objectives
                assert is_better(plan_key(a), plan_key(b)) and not is_better(plan_key(b), plan_key(a))
    assert not is_better((0, 100.0), (0, 100.0 + 1e-8))  # float noise is no improvement
    assert is_better((0, 100.0), (0, 100.1)) and is_better((1, 1e9), (2, 0.0))


def test_encode_decode_round_trip():
    """encode_routes and decode_plan are inverse; unserved tasks get AGV -1."""
    ci = _generated("graph", 0)
    rng = np.random.default_rng(3)
    order, agv = _random_plans(ci, rng, 20, unserved=True)
    plans = [decode_plan(order[b], agv[b], ci.num_agvs) for b in range(20)]
    order2, agv2 = encode_routes(ci, plans)
    assert [decode_plan(order2[b], agv2[b], ci.num_agvs) for b in range(20)] == plans
    np.testing.assert_array_equal(batch_evaluate(ci, order2, agv2).objective,
                                  batch_evaluate(ci, order, agv).objective)


def test_labels_from_cuts_splits_the_tour_into_consecutive_pieces():
    """Cut points c give AGV a the positions c[a-1] <= i < c[a]."""
    labels = labels_from_cuts(np.array([[0, 2], [3, 3], [1, 4], [4, 4]]), 4)
    np.testing.assert_array_equal(labels, [[1, 1, 2, 2], [0, 0, 0, 2], [0, 1, 1, 1], [0, 0, 0, 0]])


@pytest.mark.parametrize(
    "order, agv, field",
    [
        ([[0, 1]], [[0, 0]], "order: expected shape"),
        ([[0, 0, 1]], [[0, 0, 0]], "order[0]: not a permutation"),
        ([[0, 1, 2]], [[0, 0]], "agv: expected shape"),
        ([[0, 1, 2]], [[0, 5, 0]], "agv[0]: AGV index outside"),
        ([[0, 1, 2]], [[0, -2, 0]], "agv[0]: AGV index outside"),
        ([[0.0, 1.0, 2.0]], [[0, 0, 0]], "integer arrays"),
    ],
)
def test_bad_batches_are_rejected_naming_the_argument(order, agv, field):
    """A malformed batch raises ValueError that names the argument and the plan."""
    ci = compile_instance(parse_instance(HAND_MADE["one-way-graph"], "g"))
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        batch_evaluate(ci, np.array(order), np.array(agv))


def test_encode_routes_rejects_bad_plans():
    """encode_routes names the plan and the route of a bad task index or a repeated task."""
    ci = compile_instance(parse_instance(HAND_MADE["one-way-graph"], "g"))
    with pytest.raises(ValueError, match=r"routes_batch\[0\]\[1\]: task 't0' appears twice"):
        encode_routes(ci, [((0,), (0,))])
    with pytest.raises(ValueError, match=r"routes_batch\[0\]: 1 routes"):
        encode_routes(ci, [((0,),)])
    with pytest.raises(ValueError, match="out of range"):
        encode_routes(ci, [((7,), ())])


def test_bench_reports_both_rates():
    """The benchmark entry point measures both evaluators (no timing assert: only that it runs)."""
    from hybrid_sched.batch_eval import bench

    r = bench(num_tasks=8, batch=4, seconds=0.01)
    assert r["plain_evals_per_s"] > 0 and r["batch_evals_per_s"] > 0
    assert math.isclose(r["ratio"], r["batch_evals_per_s"] / r["plain_evals_per_s"])
