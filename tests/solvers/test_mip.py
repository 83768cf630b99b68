"""The HiGHS MILP solver: spec optima, brute-force agreement, honest statuses."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.errors import SolverRefusedError
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.mip import MAX_ARCS, MipSolver

EXAMPLES = Path(__file__).resolve().parents[2].parent / "shared" / "spec" / "examples"  # ../shared beside the checkout
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))


def tiny_instance(rng: random.Random, num_tasks: int, num_agvs: int) -> dict:
    """A random tiny euclidean instance exercising every term and mode of the objective."""
    nodes = [{"id": f"N{i}", "x": rng.randint(0, 9), "y": rng.randint(0, 9)} for i in range(6)]
    agvs = [{"id": f"a{a}", "start": rng.choice(nodes)["id"], "speed": rng.choice([1.0, 1.5, 0.8]),
             "available_at": rng.choice([0.0, 0.0, 3.0]), "max_distance": rng.choice([None, None, 15.0, 25.0])}
            for a in range(num_agvs)]
    tasks = []
    for j in range(num_tasks):
        release = rng.choice([0.0, 0.0, 5.0, 12.0])
        tasks.append({"id": f"t{j}", "pickup": rng.choice(nodes)["id"], "delivery": rng.choice(nodes)["id"],
                      "release": release, "due": rng.choice([None, release + rng.randint(5, 30)]),
                      "pickup_service": rng.choice([0.0, 1.0]), "delivery_service": rng.choice([0.0, 2.0]),
                      "weight": rng.choice([1.0, 2.0])})
    return {
        "format": "hybrid-sched/instance@1", "name": "tiny", "map": {"metric": "euclidean", "nodes": nodes},
        "agvs": agvs, "tasks": tasks,
        "objective": {"makespan": rng.choice([1.0, 0.0, 0.5]), "mean_completion": rng.choice([0.0, 0.5]),
                      "distance": rng.choice([0.0, 0.1]), "tardiness": {"alpha": 1.0, "k": rng.choice([1, 2, 1.5])}},
        "constraints": {"zeta": rng.choice([1.0, 1.2, 1.5]), "balance": rng.choice(["soft", "hard", "off"]),
                        "deadlines": rng.choice(["soft", "hard", "off"]),
                        "return_to_start": rng.choice([True, False]),
                        "penalty": {"mu": rng.choice([10.0, 100.0]), "a": rng.choice([1, 2]), "b": 1}},
    }


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_mip_reproduces_spec_examples(path):
    """Every spec example: the independent optimum (rel 1e-4) or a proven infeasibility."""
    expected = json.loads(path.with_name(path.stem + ".expected.json").read_text())
    ci = load_instance(path)
    sol = MipSolver().solve(ci, Budget(time_limit_s=30.0))
    want = expected["optimal_objective"]
    if want is None:
        assert sol.status == "infeasible"
        assert sol.evaluation is None
    else:
        assert sol.status == "optimal"
        assert sol.objective == pytest.approx(want, rel=1e-4)
        assert sol.bound is not None and sol.bound <= sol.objective
        assert sol.bound == pytest.approx(want, rel=1e-4)
        assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()


@pytest.mark.parametrize("seed", range(12))
def test_mip_equals_brute_force(seed):
    """On tiny random instances (every objective term and constraint mode) mip == brute."""
    rng = random.Random(1000 + seed)
    num_tasks, num_agvs = rng.choice([(2, 1), (3, 2), (4, 2), (4, 1), (3, 3)])
    ci = compile_instance(parse_instance(tiny_instance(rng, num_tasks, num_agvs)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver().solve(ci, Budget(time_limit_s=30.0))
    assert sol.status == brute.status
    if brute.objective is not None:
        assert sol.objective == pytest.approx(brute.objective, rel=1e-6, abs=1e-9)
        assert sol.bound <= brute.objective + 1e-9


@pytest.mark.parametrize("timing", ["bigm", "flow", "both"])
@pytest.mark.parametrize("seed", range(3))
def test_mip_every_timing_model_is_exact(timing, seed):
    """Each way of tying times to arcs (big-M, time flow, both) gives the brute-force optimum."""
    rng = random.Random(3000 + seed)
    ci = compile_instance(parse_instance(tiny_instance(rng, 4, 2)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver(timing=timing).solve(ci, Budget(time_limit_s=30.0))
    assert sol.status == brute.status
    assert sol.stats["phases"][0]["timing"] == timing
    if brute.objective is not None:
        assert sol.objective == pytest.approx(brute.objective, rel=1e-6, abs=1e-9)


def test_mip_rejects_an_unknown_timing():
    """A misspelt model option is an error naming it, not a silent default."""
    with pytest.raises(ValueError, match="timing"):
        MipSolver(timing="big-m")


def test_mip_zero_duration_tasks_need_no_time_to_order():
    """Tasks with zero services at one node (no timing can order them): MTZ keeps routes whole."""
    doc = {
        "format": "hybrid-sched/instance@1", "name": "zero", "map": {"metric": "euclidean",
        "nodes": [{"id": "A", "x": 0, "y": 0}, {"id": "B", "x": 3, "y": 4}]},
        "agvs": [{"id": "a0", "start": "A"}, {"id": "a1", "start": "B", "available_at": 2.0}],
        "tasks": [{"id": f"t{j}", "pickup": "B", "delivery": "B"} for j in range(3)]
        + [{"id": "t3", "pickup": "A", "delivery": "B", "release": 1.0}],
        "objective": {"makespan": 1.0, "mean_completion": 0.5},
        "constraints": {"balance": "soft", "zeta": 1.2},
    }
    ci = compile_instance(parse_instance(doc))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver().solve(ci, Budget(time_limit_s=30.0))
    assert sol.status == "optimal"
    assert sorted(j for r in sol.routes for j in r) == [0, 1, 2, 3]
    assert sol.objective == pytest.approx(brute.objective, rel=1e-9)


def test_mip_tiny_time_limit_returns_an_honest_plan():
    """With almost no time, the rule plan (or nothing better) comes back, never claimed optimal."""
    rng = random.Random(7)
    doc = tiny_instance(rng, 12, 3)
    doc["constraints"].update(balance="soft", deadlines="soft")
    ci = compile_instance(parse_instance(doc))
    sol = MipSolver().solve(ci, Budget(time_limit_s=0.3))
    assert sol.status in ("feasible", "unknown")
    assert sol.evaluation is not None
    assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()


def test_mip_refuses_models_beyond_its_size_cap():
    """Above MAX_ARCS arc variables the solver refuses (naming the alternative), it does not hang."""
    num_tasks = int((MAX_ARCS / 3) ** 0.5) + 1
    doc = {
        "format": "hybrid-sched/instance@1", "name": "big", "map": {"metric": "euclidean",
        "nodes": [{"id": "A", "x": 0, "y": 0}, {"id": "B", "x": 1, "y": 0}]},
        "agvs": [{"id": f"a{a}", "start": "A"} for a in range(3)],
        "tasks": [{"id": f"t{j}", "pickup": "A", "delivery": "B"} for j in range(num_tasks)],
    }
    ci = compile_instance(parse_instance(doc))
    with pytest.raises(SolverRefusedError, match="cpsat or routing"):
        MipSolver().solve(ci, Budget(time_limit_s=1.0))
