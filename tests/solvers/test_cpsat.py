"""The CP-SAT solver: exact optima, honest statuses, the deadline, determinism.

- It reproduces the optimum of every spec example (relative 1e-4) and the two
  infeasibility verdicts, also as exit code 3 of ``hybrid-sched solve``.
- On tiny random instances (every map form, squared tardiness, soft and hard
  constraints, ranges, return legs) it equals the brute-force optimum and its
  bound never exceeds it, and says ``optimal``; so does the circuit model
  alone on decimal data (exact at the chosen resolution).
- The circuit model's own objective (``stats["model_objective"]``) agrees
  with the evaluator's within the rounding-error bound it states; the route
  model's value of its plan never exceeds the real one (it is a relaxation).
- A hard deadline met exactly (irrational travel times) is not declared
  infeasible: the scaled model is a relaxation.
- ``Budget(deterministic=True)`` gives the same schedule twice; a budget too
  small for any search still returns the rule schedule.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched import cli
from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import load_instance, parse_instance
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.cpsat import CERTIFIED_GAP, CpSatSolver

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))
REL = 1e-4


def _close(a: float, b: float, rel: float = REL) -> bool:
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_examples_optimum_or_infeasible(path: Path) -> None:
    """Every example's optimum (relative 1e-4) or its infeasibility verdict; the bound is below the optimum."""
    expected = json.loads(path.with_name(path.stem + ".expected.json").read_text())
    ci = load_instance(path)
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=30.0), seed=0)
    opt = expected.get("optimal_objective")
    if opt is None:
        assert sol.status == "infeasible"
        return
    assert sol.status in ("optimal", "feasible")
    assert _close(sol.objective, opt), (sol.objective, opt)
    assert sol.bound is not None and sol.bound <= opt * (1 + 1e-9) + 1e-9
    assert sol.status == "optimal"
    assert sol.stats["certified_gap"] <= CERTIFIED_GAP


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_examples_circuit_model_alone(path: Path) -> None:
    """The circuit model alone (no route enumeration) reaches every example's optimum or verdict.

    Its certificate rests on the rounding-error bound, so inexact data (speeds like
    1.38, euclidean maps) may leave it ``feasible`` with a bound within 1e-3.
    """
    expected = json.loads(path.with_name(path.stem + ".expected.json").read_text())
    sol = CpSatSolver(routes=False).solve(load_instance(path), Budget(time_limit_s=30.0), seed=0)
    opt = expected.get("optimal_objective")
    if opt is None:
        assert sol.status == "infeasible"
        return
    assert _close(sol.objective, opt), (sol.objective, opt)
    assert sol.stats["cp_status"] == "OPTIMAL"
    assert sol.bound <= opt * (1 + 1e-9) + 1e-9
    assert (sol.objective - sol.bound) / max(1.0, sol.objective) <= 1e-3
    if sol.stats["delta_t"] == 0.0:
        assert sol.status == "optimal"


@pytest.mark.parametrize("name", ["ex-013-hard-deadlines", "ex-014-infeasible"])
def test_cli_exit_code_3_on_infeasible(name: str, tmp_path: Path) -> None:
    """``hybrid-sched solve X --solver cpsat`` exits 3 on a proven infeasible instance and still writes JSON."""
    out = tmp_path / "sol.json"
    code = cli.main(["solve", str(EXAMPLES / f"{name}.json"), "--solver", "cpsat", "--time-limit", "20",
                     "--output", str(out)])
    assert code == 3
    assert json.loads(out.read_text())["status"] == "infeasible"


def _random_instance(seed: int, *, decimal: bool) -> dict:
    """A tiny instance; ``decimal``: grid map, speed 1, one-decimal times (exact in ticks)."""
    rng = np.random.default_rng(seed)
    num_tasks = int(rng.integers(3, 6))
    num_agvs = int(rng.integers(1, 4))
    if decimal:
        rows = ["." * 6 for _ in range(5)]
        cells = [f"r{r}c{c}" for r in range(5) for c in range(6)]
        mp: dict = {"grid": rows}
    else:
        pts = rng.uniform(0, 20, size=(7, 2)).round(2)
        cells = [f"n{i}" for i in range(7)]
        nodes = [{"id": c, "x": float(x), "y": float(y)} for c, (x, y) in zip(cells, pts)]
        mp = {"metric": "euclidean", "nodes": nodes}
    start = cells[int(rng.integers(len(cells)))]
    agvs = []
    for a in range(num_agvs):
        agv = {"id": f"a{a}", "start": start if a < 2 else cells[int(rng.integers(len(cells)))]}
        if not decimal:
            agv["speed"] = float(rng.choice([1.0, 1.3, 0.85]))
            agv["available_at"] = float(rng.choice([0.0, 2.5]))
        if rng.random() < 0.3:
            agv["max_distance"] = float(rng.integers(10, 30))
        agvs.append(agv)
    tasks = []
    for j in range(num_tasks):
        p, d = rng.choice(len(cells), size=2, replace=False)
        release = round(float(rng.uniform(0, 10)), 1)
        tasks.append({"id": f"t{j}", "pickup": cells[p], "delivery": cells[d], "release": release,
                      "due": round(release + float(rng.uniform(8, 30)), 1),
                      "pickup_service": round(float(rng.uniform(0, 2)), 1),
                      "delivery_service": round(float(rng.uniform(0, 2)), 1),
                      "weight": float(rng.choice([1.0, 2.0]))})
    k = int(rng.choice([1, 2]))
    return {
        "format": "hybrid-sched/instance@1", "name": f"rnd-{seed}-{'dec' if decimal else 'real'}", "map": mp,
        "agvs": agvs, "tasks": tasks,
        "objective": {"makespan": 1.0, "mean_completion": float(rng.choice([0.0, 0.5])),
                      "distance": float(rng.choice([0.0, 0.1])), "tardiness": {"alpha": 1.0, "k": k}},
        "constraints": {"zeta": float(rng.choice([1.2, 1.5])), "balance": str(rng.choice(["soft", "hard", "off"])),
                        "deadlines": str(rng.choice(["soft", "soft", "hard"])),
                        "return_to_start": bool(rng.random() < 0.5),
                        "penalty": {"mu": 10.0, "a": int(rng.choice([1, 1, 2])), "b": 1}},
    }


CASES = [(seed, dec, routes) for seed in range(8) for dec in (True, False) for routes in (True, False)]


@pytest.mark.parametrize(("seed", "decimal", "routes"), CASES,
                         ids=[f"s{s}-{'dec' if d else 'real'}-{'routes' if r else 'circuit'}" for s, d, r in CASES])
def test_equals_brute_force(seed: int, decimal: bool, routes: bool) -> None:
    """cpsat equals the brute-force optimum; bound <= optimum; it says optimal (circuit alone: on decimal data)."""
    ci = compile_instance(parse_instance(_random_instance(seed, decimal=decimal)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0), seed=0)
    sol = CpSatSolver(routes=routes).solve(ci, Budget(time_limit_s=30.0), seed=0)
    if brute.status == "infeasible":
        assert sol.status == "infeasible"
        return
    assert brute.status == "optimal"
    assert sol.status in ("optimal", "feasible"), sol.stats
    assert _close(sol.objective, brute.objective), (sol.objective, brute.objective)
    assert sol.bound <= brute.objective * (1 + 1e-9) + 1e-9
    if routes or decimal:
        assert sol.status == "optimal"
    if decimal:
        assert sol.stats["delta_t"] < 1e-9
    if sol.status == "optimal":
        assert sol.stats["certified_gap"] <= CERTIFIED_GAP


@pytest.mark.parametrize(("seed", "decimal"), [(1, True), (6, False), (7, False)])
def test_model_objective_matches_evaluator(seed: int, decimal: bool) -> None:
    """CP-SAT's own (unscaled) objective is the evaluator's, within the rounding bound it states."""
    ci = compile_instance(parse_instance(_random_instance(seed, decimal=decimal)))
    sol = CpSatSolver(routes=False).solve(ci, Budget(time_limit_s=30.0), seed=0)
    real = sol.stats["cpsat_plan_objective"]  # the evaluator on CP-SAT's own plan
    diff = abs(sol.stats["model_objective"] - real)
    assert diff <= sol.stats["model_error_bound"] + 1e-9 * max(1.0, real)
    if decimal:
        assert diff <= 1e-9 * max(1.0, real)


@pytest.mark.parametrize(("seed", "exact"), [(1, False), (5, False), (6, False), (6, True), (7, False)])
def test_route_model_is_a_relaxation(seed: int, exact: bool) -> None:
    """The set-partitioning model values its plan at most at the real objective; its bound <= the optimum."""
    from hybrid_sched.evaluator import evaluate
    from solvers.cpsat_routes import enumerate_columns, solve_master

    ci = compile_instance(parse_instance(_random_instance(seed, decimal=False)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0), seed=0)
    incumbent = brute.objective * 1.5 if exact else math.inf
    groups: dict = {}
    for a, agv in enumerate(ci.instance.agvs):
        groups.setdefault((agv.start, agv.speed, agv.available_at, agv.max_distance), []).append(a)
    columns = [None] * ci.num_agvs
    for members in groups.values():
        cols = enumerate_columns(ci, members[0], incumbent, lambda: False, balance_exact=exact)
        for a in members:
            columns[a] = cols
    res = solve_master(ci, columns, list(groups.values()), {"max_time_in_seconds": 20.0, "num_workers": 1},
                       incumbent)
    assert res.cp_status == "OPTIMAL"
    real = evaluate(ci, res.routes).objective
    assert res.model_objective <= real * (1 + 1e-9) + 1e-9
    assert res.bound <= brute.objective * (1 + 1e-9) + 1e-9


def test_tight_hard_deadline_is_not_infeasible() -> None:
    """A due time met exactly by the only plan (irrational travel) stays feasible: the model is relaxed."""
    doc = {
        "format": "hybrid-sched/instance@1", "name": "tight",
        "map": {"metric": "euclidean", "nodes": [{"id": "A", "x": 0.0, "y": 0.0}, {"id": "B", "x": 1.0, "y": 1.0},
                                                 {"id": "C", "x": 3.0, "y": 2.0}]},
        "agvs": [{"id": "a", "start": "A", "speed": 1.3}],
        "tasks": [{"id": "t0", "pickup": "B", "delivery": "C", "release": 0.0, "due": 1000.0}],
        "constraints": {"deadlines": "hard", "balance": "off"},
    }
    ci = compile_instance(parse_instance(doc))
    exact_completion = (math.sqrt(2) + math.sqrt(5)) / 1.3
    doc["tasks"][0]["due"] = exact_completion
    ci = compile_instance(parse_instance(doc))
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=10.0), seed=0)
    assert sol.status in ("optimal", "feasible")
    assert _close(sol.objective, exact_completion, 1e-9)


def test_deterministic_same_schedule_twice() -> None:
    """With ``deterministic`` and one seed, two solves give the same routes."""
    ci = load_instance(EXAMPLES / "ex-008-graph.json")
    runs = [CpSatSolver().solve(ci, Budget(time_limit_s=20.0, deterministic=True), seed=3) for _ in range(2)]
    assert runs[0].routes == runs[1].routes
    assert runs[0].stats["num_workers"] == 1


def test_no_time_returns_rule_schedule() -> None:
    """A budget with no time left still returns a schedule: the rule's, feasible (it is valid here)."""
    ci = load_instance(EXAMPLES / "ex-000-grid.json")
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=0.0), seed=0)
    assert sol.status == "feasible"
    assert sol.stats["schedule_from"] == "rule"
    assert sol.evaluation.is_valid


TINY = Path(__file__).resolve().parents[2] / "instances" / "tiny"


def _tiny_optima() -> list[dict]:
    import csv

    path = TINY / "optima.csv"
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("row", _tiny_optima(), ids=lambda r: r["instance"])
def test_tiny_suite_equals_brute_force_optima(row: dict) -> None:
    """Every instance of instances/tiny: cpsat says optimal with the brute-force optimum (or infeasible)."""
    sol = CpSatSolver().solve(load_instance(TINY / f"{row['instance']}.json"), Budget(time_limit_s=30.0), seed=0)
    if row["status"] == "infeasible":
        assert sol.status == "infeasible"
        return
    assert sol.status == "optimal"
    assert _close(sol.objective, float(row["optimal_objective"]))
