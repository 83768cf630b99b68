"""The genetic-algorithm baseline: honest statuses, never better than the optimum, reproducible."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.ga import GeneticSolver, order_crossover
from solvers.registry import get_solver

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXAMPLE_NAMES = sorted(p.name[: -len(".json")] for p in EXAMPLES.glob("ex-*.json")
                       if not p.name.endswith(".expected.json"))


def _expected(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.expected.json").read_text())


def _capped(generations: int) -> Budget:
    return Budget(time_limit_s=60.0, iterations=generations)


@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_never_beats_the_optimum_and_never_claims_optimal(name):
    """On the spec examples the GA's valid plans are no better than the proven optimum; statuses are honest."""
    ci = load_instance(EXAMPLES / f"{name}.json")
    sol = GeneticSolver().solve(ci, _capped(60), seed=0)
    opt = _expected(name)["optimal_objective"]
    ev = evaluate(ci, sol.routes)
    assert sol.status in ("feasible", "unknown")
    assert sol.bound is None
    assert (sol.status == "feasible") == ev.is_valid
    assert sol.stats["ga_objective"] == pytest.approx(sol.objective, rel=1e-9)
    if opt is None:  # infeasible instance: the best attempt is returned, not claimed
        assert sol.status == "unknown" and ev.violations
    else:
        assert sol.objective >= opt * (1 - 1e-9)
    check = check_solution(ci, solution_to_dict(ci, sol))
    assert check.problems == ()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finds_the_optimum_of_ex001(seed):
    """The GA is a real peer: it reaches the proven optimum of ex-001 within 100 generations."""
    ci = load_instance(EXAMPLES / "ex-001-grid.json")
    sol = GeneticSolver().solve(ci, _capped(100), seed=seed)
    assert sol.status == "feasible"
    assert sol.objective == pytest.approx(_expected("ex-001-grid")["optimal_objective"], rel=1e-9)


def _tiny_dict(seed: int, num_tasks: int, num_agvs: int, **settings) -> dict:
    cfg = GeneratorConfig(map="graph", num_tasks=num_tasks, num_agvs=num_agvs, seed=seed, num_nodes=8,
                          extent=30.0, one_way=0.3, speed=(0.8, 1.5), available_at=(0.0, 10.0), **settings)
    return generate_instance(cfg)


@pytest.mark.parametrize("seed, settings", [
    (1, {"balance": "soft", "deadlines": "soft", "k": 1.5, "tightness": (1.0, 2.0)}),
    (2, {"balance": "hard", "deadlines": "off", "zeta": 1.3, "return_to_start": True}),
    (3, {"balance": "off", "deadlines": "hard", "tightness": (2.0, 6.0), "max_distance": 80.0}),
])
def test_never_beats_brute_force_on_tiny_dict_instances(seed, settings):
    """On tiny generated instances the GA's objective is never below the brute-force optimum."""
    ci = compile_instance(parse_instance(_tiny_dict(seed, 4, 2, **settings), "tiny"))
    exact = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = GeneticSolver().solve(ci, _capped(40), seed=seed)
    if exact.status == "infeasible":
        assert sol.status == "unknown"
    else:
        assert exact.status == "optimal"
        if sol.status == "feasible":
            assert sol.objective >= exact.objective * (1 - 1e-9)
    assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()


def test_same_seed_and_generation_cap_give_the_same_result():
    """Determinism: same seed + generation cap -> identical plan and convergence curve."""
    ci = compile_instance(parse_instance(_tiny_dict(5, 12, 3), "det"))
    a = GeneticSolver().solve(ci, _capped(30), seed=7)
    b = GeneticSolver().solve(ci, _capped(30), seed=7)
    assert a.routes == b.routes
    assert a.stats["best_per_generation"] == b.stats["best_per_generation"]
    assert a.stats["generations"] == 30 and a.stats["stop_reason"] == "generation_cap"


def test_deterministic_budget_without_a_cap_uses_the_deterministic_cap():
    """Budget(deterministic=True) with no generation cap stops at deterministic_generations, reproducibly."""
    ci = compile_instance(parse_instance(_tiny_dict(5, 12, 3), "det"))
    runs = [GeneticSolver(deterministic_generations=15).solve(ci, Budget(time_limit_s=60.0, deterministic=True), seed=3)
            for _ in range(2)]
    assert runs[0].stats["generations"] == 15 and runs[0].stats["stop_reason"] == "generation_cap"
    assert runs[0].routes == runs[1].routes


def test_stats_hold_the_convergence_curve():
    """best_per_generation has one entry per generation plus the first population and never rises (soft constraints)."""
    ci = compile_instance(parse_instance(_tiny_dict(6, 10, 3), "curve"))
    sol = GeneticSolver().solve(ci, _capped(25), seed=0)
    curve = sol.stats["best_per_generation"]
    assert len(curve) == sol.stats["generations"] + 1 == 26
    assert len(sol.stats["elapsed_s_per_generation"]) == len(curve)
    assert all(later <= earlier for earlier, later in itertools.pairwise(curve))
    assert curve[-1] == pytest.approx(sol.objective, rel=1e-9)
    assert sol.stats["evaluations"] == 50 + 25 * 48


def test_starts_from_the_rule_plan():
    """The first population holds the rule's plan, so the GA is never worse than the rule."""
    from solvers.rule import RuleSolver

    ci = compile_instance(parse_instance(_tiny_dict(8, 15, 4), "rule"))
    rule = RuleSolver().solve(ci, Budget(time_limit_s=5.0))
    sol = GeneticSolver().solve(ci, _capped(0), seed=0)
    assert sol.stats["generations"] == 0
    assert sol.objective <= rule.objective * (1 + 1e-12)


def test_returns_within_a_small_time_limit():
    """With only a time limit the GA stops on it and returns a valid plan (no timing assert)."""
    cfg = GeneratorConfig(map="warehouse", num_tasks=30, num_agvs=4, seed=4)
    ci = compile_instance(parse_instance(generate_instance(cfg), "timed"))
    sol = get_solver("ga").solve(ci, Budget(time_limit_s=0.3), seed=0)
    assert sol.stats["stop_reason"] == "time_limit"
    assert sol.status == "feasible"
    assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()


def test_single_task_and_single_agv_edge_cases():
    """One task, one AGV or more AGVs than tasks: every chromosome still decodes to a full plan."""
    for n, m in [(1, 1), (1, 3), (3, 1), (2, 4)]:
        ci = compile_instance(parse_instance(_tiny_dict(9, n, m), "edge"))
        sol = GeneticSolver(population_size=6, num_elites=1).solve(ci, _capped(5), seed=0)
        assert sorted(t for r in sol.routes for t in r) == list(range(n))


def test_order_crossover_keeps_a_slice_of_the_first_parent_and_the_order_of_the_second():
    """OX children are permutations; outside the kept slice the second parent's relative order is kept."""
    rng = np.random.default_rng(0)
    n = 9
    p1 = np.argsort(rng.random((500, n)), axis=1)
    p2 = np.argsort(rng.random((500, n)), axis=1)
    child = order_crossover(p1, p2, np.random.default_rng(1))
    assert (np.sort(child, axis=1) == np.arange(n)).all()
    for c, a, b in zip(child, p1, p2):
        same = c == a
        # the positions equal to parent 1 include one contiguous slice; the other tasks follow parent 2 cyclically
        kept = set(c[same].tolist())
        rest_c = [t for t in c.tolist() if t not in kept]
        rest_b = [t for t in b.tolist() if t not in kept]
        if rest_b:
            k = rest_b.index(rest_c[0])
            assert rest_c == rest_b[k:] + rest_b[:k]


@pytest.mark.parametrize("kwargs, field", [
    ({"population_size": 1}, "population_size"),
    ({"tournament_size": 0}, "tournament_size"),
    ({"crossover_rate": 1.5}, "crossover_rate"),
    ({"mutation_rate": -0.1}, "mutation_rate"),
    ({"num_elites": 50}, "num_elites"),
    ({"max_generations": -1}, "max_generations"),
    ({"deterministic_generations": 1.5}, "deterministic_generations"),
])
def test_bad_settings_are_rejected_naming_the_setting(kwargs, field):
    """A bad constructor argument raises ValueError naming it."""
    with pytest.raises(ValueError, match=field):
        GeneticSolver(**kwargs)


def test_registered_with_the_paper_defaults():
    """'ga' is in the registry and its defaults are the settings of spec/ippo.md section 4."""
    ga = get_solver("ga")
    assert isinstance(ga, GeneticSolver) and ga.name == "ga"
    assert (ga.population_size, ga.tournament_size, ga.crossover_rate, ga.mutation_rate, ga.num_elites) == (
        50, 3, 0.9, 0.1, 2)
