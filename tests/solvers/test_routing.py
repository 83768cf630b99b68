"""The OR-Tools routing heuristic: valid plans, never better than the proven optimum, no claims."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.routing import RoutingSolver
from solvers.rule import RuleSolver

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))
SOLUTIONS = 20


def _work_capped() -> Budget:
    """A work limit (``SOLUTIONS`` routing solutions) under a clock that never binds on these tiny cases.

    The plan, and so the status, then does not depend on how loaded the machine is
    (a 0.5 s limit at load 9 could end the search before its first solution).
    """
    return Budget(time_limit_s=60.0, iterations=SOLUTIONS)


def tiny_instance(rng: random.Random, num_tasks: int, num_agvs: int) -> dict:
    """A random tiny graph instance with releases, dues, speeds, ranges and every mode."""
    nodes = [{"id": f"N{i}", "x": float(rng.randint(0, 9)), "y": float(rng.randint(0, 9))} for i in range(6)]
    edges = [{"from": f"N{i}", "to": f"N{i + 1}"} for i in range(5)] + [{"from": "N5", "to": "N0"},
                                                                          {"from": "N1", "to": "N4"}]
    agvs = [{"id": f"a{a}", "start": rng.choice(nodes)["id"], "speed": rng.choice([1.0, 2.0]),
             "available_at": rng.choice([0.0, 4.0]), "max_distance": rng.choice([None, 30.0])}
            for a in range(num_agvs)]
    tasks = []
    for j in range(num_tasks):
        release = rng.choice([0.0, 6.0])
        tasks.append({"id": f"t{j}", "pickup": rng.choice(nodes)["id"], "delivery": rng.choice(nodes)["id"],
                      "release": release, "due": rng.choice([None, release + rng.randint(8, 40)]),
                      "pickup_service": 1.0, "delivery_service": rng.choice([0.0, 1.0])})
    return {
        "format": "hybrid-sched/instance@1", "name": "tiny", "map": {"nodes": nodes, "edges": edges},
        "agvs": agvs, "tasks": tasks,
        "objective": {"makespan": 1.0, "mean_completion": rng.choice([0.0, 0.5]),
                      "distance": rng.choice([0.0, 0.2]), "tardiness": {"alpha": 1.0, "k": rng.choice([1, 2])}},
        "constraints": {"zeta": 1.3, "balance": rng.choice(["soft", "off"]),
                        "deadlines": rng.choice(["soft", "hard", "off"]),
                        "return_to_start": rng.choice([True, False]), "penalty": {"mu": 10.0}},
    }


def _check(ci, sol) -> None:
    assert sol.status in ("feasible", "unknown")
    assert sol.evaluation is not None
    assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()
    assert sol.status == ("feasible" if sol.evaluation.is_valid else "unknown")


@pytest.mark.parametrize("seed", range(8))
def test_routing_never_beats_brute_force(seed):
    """On tiny random instances: a checked plan, no better than the optimum, no proof claimed."""
    rng = random.Random(2000 + seed)
    num_tasks, num_agvs = rng.choice([(3, 1), (3, 2), (4, 2), (5, 2)])
    ci = compile_instance(parse_instance(tiny_instance(rng, num_tasks, num_agvs)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = RoutingSolver().solve(ci, _work_capped())
    _check(ci, sol)
    if sol.status == "feasible":
        assert brute.status == "optimal"
        assert sol.objective >= brute.objective * (1 - 1e-9) - 1e-9
    assert sol.bound is None


@pytest.mark.parametrize("path", [p for p in EXAMPLE_FILES if p.stem in
                                  ("ex-000-grid", "ex-008-graph", "ex-011-euclid", "ex-013-hard-deadlines")],
                         ids=lambda p: p.stem)
def test_routing_on_spec_examples(path):
    """Spec examples: never below the optimum, never 'feasible' where none exists."""
    expected = json.loads(path.with_name(path.stem + ".expected.json").read_text())
    ci = load_instance(path)
    sol = RoutingSolver().solve(ci, _work_capped())
    _check(ci, sol)
    want = expected["optimal_objective"]
    if want is None:
        assert sol.status == "unknown"
    else:
        assert sol.status == "feasible"
        assert sol.objective >= want * (1 - 1e-9)


def test_routing_respects_a_small_time_limit_on_a_larger_instance():
    """Twelve tasks, three AGVs, a fraction of a second: still a checked plan (routing or rule)."""
    rng = random.Random(11)
    doc = tiny_instance(rng, 12, 3)
    ci = compile_instance(parse_instance(doc))
    sol = RoutingSolver().solve(ci, Budget(time_limit_s=0.3))
    _check(ci, sol)
    assert sol.stats["plan_from"] in ("routing", "rule")


def test_routing_stats_record_the_native_status():
    """The routing status is reported by name, and the plan is no worse than its rule seed."""
    ci = load_instance(EXAMPLES / "ex-006-graph.json")
    sol = RoutingSolver().solve(ci, _work_capped())
    assert sol.stats["routing_status"].startswith("ROUTING_")
    rule = RuleSolver().solve(ci, Budget(time_limit_s=1.0))
    assert sol.objective <= rule.objective + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_routing_from_a_hint_is_never_worse_than_the_hint(seed):
    """``hint_routes`` (the hybrid's incumbent) starts the search and is offered to the result: never worse."""
    from hybrid_sched.evaluator import evaluate, plan_key

    rng = random.Random(100 + seed)
    ci = compile_instance(parse_instance(tiny_instance(rng, 6, 2)))
    tasks = list(range(ci.num_tasks))
    rng.shuffle(tasks)
    hint = (tuple(tasks[:3]), tuple(tasks[3:]))
    sol = RoutingSolver(first_solution="RULE", hint_routes=hint).solve(ci, _work_capped(), seed=0)
    assert plan_key(evaluate(ci, sol.routes)) <= plan_key(evaluate(ci, hint))
    with pytest.raises(ValueError, match="hint_routes"):
        RoutingSolver(first_solution="RULE", hint_routes=[hint[0]]).solve(ci, _work_capped(), seed=0)
