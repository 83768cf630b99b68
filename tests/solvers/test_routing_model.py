"""The one-node-per-task routing model: its cost is the evaluator's objective, its search reaches optima.

These tests build the OR-Tools model directly (``solvers.routing_model``) and
read given plans into it, so that the model's cost of a plan can be held
against the evaluator's objective of the same plan.
"""

from __future__ import annotations

import math
import random

import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import parse_instance
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.routing import RULE_START, RoutingSolver, insertion_seconds
from solvers.routing_model import COST_RES, build_model, hinge_value, tardiness_hinges


def integer_instance(rng: random.Random, num_tasks: int, num_agvs: int, *, balance: str = "off",
                     k: float = 1, deadlines: str | None = None) -> dict:
    """A tiny graph instance with integer edge lengths, speeds 1 or 2 and integer times (no rounding)."""
    nodes = [{"id": f"N{i}", "x": float(i), "y": 0.0} for i in range(6)]
    edges = [{"from": f"N{i}", "to": f"N{(i + 1) % 6}", "length": float(rng.randint(1, 5))} for i in range(6)]
    edges.append({"from": "N1", "to": "N4", "length": 3.0})
    agvs = [{"id": f"a{a}", "start": rng.choice(nodes)["id"], "speed": rng.choice([1.0, 2.0]),
             "available_at": rng.choice([0.0, 4.0]), "max_distance": rng.choice([None, 20.0])}
            for a in range(num_agvs)]
    tasks = []
    for j in range(num_tasks):
        release = rng.choice([0.0, 6.0, 15.0])
        tasks.append({"id": f"t{j}", "pickup": rng.choice(nodes)["id"], "delivery": rng.choice(nodes)["id"],
                      "release": release, "due": rng.choice([None, release + rng.randint(5, 30)]),
                      "pickup_service": 1.0, "delivery_service": rng.choice([0.0, 1.0]),
                      "weight": rng.choice([1.0, 2.0])})
    return {
        "format": "hybrid-sched/instance@1", "name": "integer", "map": {"nodes": nodes, "edges": edges},
        "agvs": agvs, "tasks": tasks,
        "objective": {"makespan": 1.0, "mean_completion": rng.choice([0.0, 0.5]),
                      "distance": rng.choice([0.0, 0.2]), "tardiness": {"alpha": 1.0, "k": k}},
        "constraints": {"zeta": 1.3, "balance": balance, "deadlines": deadlines or rng.choice(["soft", "off"]),
                        "return_to_start": rng.choice([True, False]), "penalty": {"mu": 10.0}},
    }


def _random_plan(rng: random.Random, n: int, m: int) -> tuple[tuple[int, ...], ...]:
    order = list(range(n))
    rng.shuffle(order)
    cuts = sorted(rng.randint(0, n) for _ in range(m - 1))
    bounds = [0, *cuts, n]
    return tuple(tuple(order[bounds[a]:bounds[a + 1]]) for a in range(m))


def _model_cost(ci, routes) -> float | None:
    """The routing model's cost of ``routes`` in objective units (None when the model rejects the plan).

    The routes are locked and the first solution completes nothing else, so the assignment is the plan.
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    model = build_model(ci, tie_break=0.0)
    routing = model.routing
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.disable_scheduling_beware_this_may_degrade_performance = True
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.LOCAL_CHEAPEST_COST_INSERTION
    params.solution_limit = 1
    params.time_limit.FromSeconds(20)
    routing.CloseModelWithParameters(params)
    if not routing.ApplyLocksToAllVehicles(model.routes_as_indices(routes), True):
        return None
    found = routing.SolveWithParameters(params)
    if found is None:
        return None
    assert model.decode(lambda i: found.Value(routing.NextVar(i))) == tuple(map(tuple, routes))
    return found.ObjectiveValue() / COST_RES


@pytest.mark.parametrize("seed", range(12))
def test_model_cost_is_the_evaluator_objective(seed):
    """k = 1, no balance term, integer times: the model prices every plan exactly as the evaluator does.

    Covers releases (waiting), mixed speeds (the release on the serving AGV's speed), available_at,
    soft and no deadlines, mean completion, the distance weight, ranges and return_to_start.
    """
    rng = random.Random(7000 + seed)
    n, m = rng.choice([(4, 1), (5, 2), (6, 3)])
    ci = compile_instance(parse_instance(integer_instance(rng, n, m)))
    for _ in range(6):
        routes = _random_plan(rng, n, m)
        assert _model_cost(ci, routes) == pytest.approx(evaluate(ci, routes).objective, rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_model_rejects_exactly_the_plans_that_break_hard_deadlines(seed):
    """Hard deadlines are cumul bounds: the model accepts a plan iff the evaluator finds it valid."""
    rng = random.Random(7100 + seed)
    ci = compile_instance(parse_instance(integer_instance(rng, 5, 2, deadlines="hard")))
    for _ in range(8):
        routes = _random_plan(rng, 5, 2)
        ev = evaluate(ci, routes)
        cost = _model_cost(ci, routes)
        assert (cost is not None) == ev.is_valid
        if cost is not None:
            assert cost == pytest.approx(ev.objective, rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_routing_reaches_the_brute_force_optimum_on_tiny_instances(seed):
    """With an exact model and a few hundred solutions the search finds the proven optimum."""
    rng = random.Random(7200 + seed)
    n, m = rng.choice([(3, 1), (4, 2), (5, 2)])
    ci = compile_instance(parse_instance(integer_instance(rng, n, m, balance=rng.choice(["off", "soft"]))))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = RoutingSolver().solve(ci, Budget(time_limit_s=60.0, iterations=300))
    assert brute.status == "optimal"
    assert sol.status == "feasible"
    assert sol.objective == pytest.approx(brute.objective, rel=1e-9)


def test_a_broken_hard_balance_is_returned_unknown_with_its_violation():
    """The model does not enforce a hard balance: the evaluator does, and the status says so."""
    rng = random.Random(3)
    doc = integer_instance(rng, 4, 3, balance="hard")
    doc["constraints"]["zeta"] = 1.0  # every AGV must finish at the same time: no plan manages it here
    ci = compile_instance(parse_instance(doc))
    sol = RoutingSolver().solve(ci, Budget(time_limit_s=60.0, iterations=50))
    assert not sol.evaluation.is_valid
    assert sol.status == "unknown"
    assert [v.constraint for v in sol.evaluation.violations] == ["balance"]
    assert sol.bound is None
    assert any(x.startswith("balance (hard") for x in sol.stats["not_in_model"])


def test_visited_plans_are_scored_by_the_evaluator():
    """Every solution the search visits is decoded and offered; the plan returned is the evaluator's best."""
    rng = random.Random(5)
    ci = compile_instance(parse_instance(integer_instance(rng, 6, 2, balance="soft")))
    sol = RoutingSolver().solve(ci, Budget(time_limit_s=60.0, iterations=40))
    assert sol.stats["solutions"] >= 1
    assert sol.stats["plan_from"] in ("routing", "rule")
    assert sol.objective == pytest.approx(evaluate(ci, sol.routes).objective)


def test_insertion_start_gives_way_to_the_rule_plan_when_it_does_not_fit_the_time_left():
    """The cost-based insertion does not watch the clock: a budget it would overrun starts from the rule plan."""
    rng = random.Random(9)
    ci = compile_instance(parse_instance(integer_instance(rng, 6, 2)))
    assert insertion_seconds(200, 20) > insertion_seconds(50, 10) > insertion_seconds(6, 2) > 0
    roomy = RoutingSolver().solve(ci, Budget(time_limit_s=60.0, iterations=20))
    assert roomy.stats["first_solution"] == "LOCAL_CHEAPEST_COST_INSERTION"
    # An estimate scaled up past the budget (as for hundreds of tasks) switches the start.
    import solvers.routing as routing_mod

    saved = routing_mod.INSERTION_S_PER_STEP
    routing_mod.INSERTION_S_PER_STEP = 1e3
    try:
        tight = RoutingSolver().solve(ci, Budget(time_limit_s=60.0, iterations=20))
    finally:
        routing_mod.INSERTION_S_PER_STEP = saved
    assert tight.stats["first_solution"] == RULE_START
    assert tight.stats["hinted"] is True
    assert tight.status == "feasible"


@pytest.mark.parametrize("k", [1.5, 2, 3])
def test_piecewise_tardiness_is_monotone_convex_and_meets_t_to_the_k_at_its_breakpoints(k):
    """The k != 1 stand-in: non-decreasing, convex, 0 at 0, equal to T^k at every breakpoint."""
    scale = 7.0
    hinges = tardiness_hinges(k, scale)
    assert all(s > 0 for _, s in hinges)
    xs = [0.25 * i for i in range(400)]
    vals = [hinge_value(hinges, x) for x in xs]
    assert vals[0] == 0.0
    assert all(b >= a for a, b in zip(vals, vals[1:]))
    slopes = [(b - a) / 0.25 for a, b in zip(vals, vals[1:])]
    assert all(s2 >= s1 - 1e-9 for s1, s2 in zip(slopes, slopes[1:]))
    for offset, _ in hinges:
        assert hinge_value(hinges, offset) == pytest.approx(offset**k, rel=1e-12, abs=1e-12)


def test_linear_tardiness_is_one_hinge():
    assert tardiness_hinges(1, 5.0) == ((0.0, 1.0),)


def test_k2_model_cost_is_within_the_chord_error_and_monotone_in_lateness():
    """k = 2: the model's tardiness cost is the chord interpolation, never below T^2, rising with lateness."""
    rng = random.Random(11)
    doc = integer_instance(rng, 1, 1, k=2, deadlines="soft")
    doc["objective"].update(mean_completion=0.0, distance=0.0)
    doc["agvs"][0]["max_distance"] = None
    costs = []
    for due in range(40, -1, -4):
        doc["tasks"][0]["due"] = max(float(due), doc["tasks"][0]["release"])
        ci = compile_instance(parse_instance(doc))
        ev = evaluate(ci, ((0,),))
        cost = _model_cost(ci, ((0,),))
        late = ev.metrics["tardiness_penalty"]
        assert cost - ev.metrics["makespan"] >= late - 1e-6  # chords lie above a convex function
        costs.append(cost)
    assert all(b >= a - 1e-9 for a, b in zip(costs, costs[1:]))
    assert costs[-1] > costs[0]


def test_release_bound_on_mixed_speeds_uses_the_serving_agv():
    """Two AGVs at speeds 1 and 2 with one released task: each single-AGV plan costs what the evaluator says."""
    rng = random.Random(13)
    doc = integer_instance(rng, 2, 2, deadlines="off")
    doc["agvs"][0]["speed"], doc["agvs"][1]["speed"] = 1.0, 2.0
    for t in doc["tasks"]:
        t["release"] = 20.0
        t["due"] = None
    ci = compile_instance(parse_instance(doc))
    assert not math.isclose(ci.speed[0], ci.speed[1])
    for routes in (((0, 1), ()), ((), (0, 1)), ((1,), (0,))):
        assert _model_cost(ci, routes) == pytest.approx(evaluate(ci, routes).objective, rel=1e-9, abs=1e-6)
