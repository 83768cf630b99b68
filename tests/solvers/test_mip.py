"""The HiGHS MILP solver: spec optima, brute-force agreement, honest statuses, and its pieces
(capacity cuts, warm starts, incumbent search, the check harness)."""

from __future__ import annotations

import csv
import itertools
import json
import math
import random
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.errors import SolverRefusedError
from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from solvers import mip, mip_arc, mip_routes
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.mip import MAX_ARCS, MipSolver

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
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


@pytest.mark.parametrize("timing", ["bigm", "flow", "both", "routes"])
@pytest.mark.parametrize("seed", range(3))
def test_mip_every_timing_model_is_exact(timing, seed):
    """Each model (arcs with big-M, time flow or both; enumerated routes) gives the brute-force optimum."""
    rng = random.Random(3000 + seed)
    ci = compile_instance(parse_instance(tiny_instance(rng, 4, 2)))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver(timing=timing).solve(ci, Budget(time_limit_s=30.0))
    assert sol.stats["phases"][0]["timing"] == timing
    if timing == "routes" and brute.status == "infeasible":
        assert sol.status in ("infeasible", "unknown")  # as in test_route_model_alone_equals_brute_force
    else:
        assert sol.status == brute.status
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

def random_routes(rng: random.Random, n: int, m: int) -> list[list[int]]:
    routes = [[] for _ in range(m)]
    for j in rng.sample(range(n), n):
        routes[rng.randrange(m)].append(j)
    return routes


def row_violation(model: mip_arc.ArcModel, val: np.ndarray) -> float:
    """Largest violation of any row or column bound of the model at ``val``."""
    R = model.R
    worst = float(np.max(np.maximum(np.asarray(R.lower) - val, val - np.asarray(R.upper))))
    for r in range(len(R.row_lower)):
        lo, hi = R.row_start[r], R.row_start[r + 1]
        act = sum(R.row_value[k] * val[R.row_index[k]] for k in range(lo, hi))
        worst = max(worst, R.row_lower[r] - act, act - R.row_upper[r])
    return worst


@pytest.mark.parametrize("seed", range(6))
def test_capacity_cuts_hold_for_every_plan(seed):
    """Every capacity row (all task subsets) holds at the evaluator's completions of random plans."""
    rng = random.Random(500 + seed)
    n, m = rng.choice([(4, 1), (5, 2), (6, 2), (6, 3)])
    ci = compile_instance(parse_instance(tiny_instance(rng, n, m)))
    model = mip_arc.ArcModel(ci, math.inf, "bigm")
    subsets = [S for size in range(1, n + 1) for S in itertools.combinations(range(n), size)]
    for _ in range(40):
        ev = evaluate(ci, random_routes(rng, n, m))
        for S in subsets:
            terms, rhs = model.capacity_cut(S)
            lhs = sum(model.occupy[j] * ev.completion[j] for j in S)
            assert lhs >= rhs - 1e-9 * max(1.0, abs(rhs)), (S, ev.routes)


def test_violated_capacity_cuts_are_violated_and_not_repeated():
    """The separation returns only rows the point breaks, each subset once."""
    doc = {
        "format": "hybrid-sched/instance@1", "name": "busy", "map": {"metric": "euclidean",
        "nodes": [{"id": "A", "x": 0, "y": 0}, {"id": "B", "x": 3, "y": 4}]},
        "agvs": [{"id": "a0", "start": "A"}, {"id": "a1", "start": "B"}],
        "tasks": [{"id": f"t{j}", "pickup": "A", "delivery": "B", "pickup_service": 1.0} for j in range(5)],
    }
    ci = compile_instance(parse_instance(doc))
    model = mip_arc.ArcModel(ci, math.inf, "bigm")
    val = np.zeros(len(model.R.lower))
    for j in range(ci.num_tasks):  # every task at its earliest completion: capacity ignored
        val[model.c[j]] = model.R.lower[model.c[j]]
    seen: set = set()
    cuts = model.violated_capacity_cuts(val, seen)
    assert cuts
    for terms, rhs in cuts:
        assert sum(coef * val[col] for col, coef in terms.items()) < rhs
    assert model.violated_capacity_cuts(val, seen) == []


@pytest.mark.parametrize("seed", range(4))
def test_canonical_warm_start_satisfies_every_row(seed):
    """With interchangeable AGVs, the canonical plan keeps its objective and is a feasible MILP point."""
    rng = random.Random(700 + seed)
    doc = tiny_instance(rng, 5, 3)
    for agv in doc["agvs"][1:]:  # AGVs 0 and 2 alike, 1 different: symmetry across a gap
        agv.update(start=doc["agvs"][0]["start"], speed=1.0, available_at=0.0, max_distance=None)
    doc["agvs"][0].update(speed=1.0, available_at=0.0, max_distance=None)
    doc["agvs"][1]["speed"] = 1.5
    doc["constraints"]["deadlines"] = "soft"
    doc["constraints"]["balance"] = "soft"
    ci = compile_instance(parse_instance(doc))
    model = mip_arc.ArcModel(ci, math.inf, "both")
    assert model.twins == 1
    for _ in range(10):
        ev = evaluate(ci, random_routes(rng, 5, 3))
        canon = mip._canonical(ci, ev)
        assert canon.objective == pytest.approx(ev.objective, rel=1e-12, abs=1e-12)
        assert row_violation(model, model.values_of(canon)) <= 1e-6


def test_incumbent_search_is_the_project_local_search():
    """The incumbent comes from ``solvers.local_search.improve`` (no private copy): same plan, same seed."""
    from solvers.local_search import improve

    rng = random.Random(3)
    doc = tiny_instance(rng, 7, 2)
    doc["constraints"].update(deadlines="soft", balance="soft")
    ci = compile_instance(parse_instance(doc))
    rule_routes = evaluate(ci, mip.dispatch_shortest_first(ci)).routes
    expected = improve(ci, rule_routes, time.monotonic() + 60.0, np.random.default_rng(0),
                       max_iters=mip.DESCENT_BATCHES)
    sol = mip.MipSolver().solve(ci, Budget(time_limit_s=60.0, deterministic=True), seed=0)
    first = evaluate(ci, expected)
    assert sol.stats["plan_from"] in ("rule", "rule+ls") or sol.stats["plan_from"].startswith("mip")
    assert not hasattr(mip, "_improve") and not hasattr(mip, "_descend")
    # the MILP starts from that incumbent: its plan is at most as costly
    assert sol.objective <= first.objective + 1e-9 * max(1.0, first.objective)


def test_capacity_cuts_keep_brute_force_optima():
    """With capacity rows and without them the MILP proves the brute-force optimum."""
    rng = random.Random(42)
    doc = tiny_instance(rng, 5, 2)
    doc["constraints"].update(deadlines="soft")
    ci = compile_instance(parse_instance(doc))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    for rounds in (0, mip.CAPACITY_ROUNDS):
        sol = mip.MipSolver(capacity_rounds=rounds).solve(ci, Budget(time_limit_s=30.0))
        assert sol.status == brute.status == "optimal"
        assert sol.objective == pytest.approx(brute.objective, rel=1e-6, abs=1e-9)
    with pytest.raises(ValueError, match="capacity_rounds"):
        mip.MipSolver(capacity_rounds=-1)


def test_check_writes_agreement_rows(tmp_path):
    """``python -m solvers.mip --check`` solves a folder and says, per instance, if it agrees."""
    rng = random.Random(9)
    rows = []
    for k in range(2):
        doc = tiny_instance(rng, 3, 2)
        doc["name"] = f"tiny-{k}"
        doc["constraints"].update(deadlines="soft", balance="soft")
        (tmp_path / f"tiny-{k}.json").write_text(json.dumps(doc))
        ci = compile_instance(parse_instance(doc))
        brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
        # the second optimum is deliberately wrong: the check must say it disagrees
        rows.append({"instance": f"tiny-{k}", "optimal_objective": brute.objective + (0 if k == 0 else 1.0)})
    with (tmp_path / "optima.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["instance", "optimal_objective"])
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "check.csv"
    rc = mip.main(["--check", str(tmp_path), "--time-limit", "20", "--out", str(out)])
    assert rc == 1
    lines = out.read_text().splitlines()
    assert lines[0].startswith("# command: python -m solvers.mip --check")
    assert lines[1].startswith("# solver: mip timing=auto capacity_rounds=20 time_limit_s=20.0")
    got = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    assert [r["instance"] for r in got] == ["tiny-0", "tiny-1"]
    assert [r["agree"] for r in got] == ["True", "False"]
    assert got[0]["status"] == "optimal" and float(got[0]["proof_time_s"]) >= 0
    assert got[1]["consistent"] == "False"
    assert lines[-1].startswith("# summary: 2/2 proven optimal, 1/2 equal to the optimum")


@pytest.mark.parametrize("seed", range(6))
def test_route_model_alone_equals_brute_force(seed):
    """The route model (its pruning and dominance) proves the brute-force optimum by itself."""
    rng = random.Random(4000 + seed)
    num_tasks, num_agvs = rng.choice([(4, 2), (5, 2), (5, 3), (6, 2)])
    doc = tiny_instance(rng, num_tasks, num_agvs)
    if seed % 2:  # interchangeable AGVs: symmetry rows and shared enumeration
        for agv in doc["agvs"]:
            agv.update(start=doc["agvs"][0]["start"], speed=1.0, available_at=0.0)
    ci = compile_instance(parse_instance(doc))
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver(timing="routes").solve(ci, Budget(time_limit_s=8.0))
    assert sol.stats["phases"][0]["timing"] == "routes"
    if brute.status == "optimal":
        assert sol.status == "optimal"
    else:  # an unprunable route model may not finish its infeasibility proof: never a plan
        assert sol.status in ("infeasible", "unknown")
    if brute.objective is not None:
        assert sol.objective == pytest.approx(brute.objective, rel=1e-6, abs=1e-9)
        assert sol.bound <= brute.objective + 1e-9


def test_undominated_keeps_the_cheaper_of_equal_finishes():
    """Dominance: same finish, lower cost wins; an earlier finish must pay kappa per unit gained."""
    # label = (route, finish, position, distance, cost, lb, mask)
    early = ((0, 1), 10.0, 0, 5.0, 20.0, 0.0, 3)
    late_cheap = ((1, 0), 12.0, 0, 5.0, 19.0, 0.0, 3)
    late_dear = ((1, 0), 12.0, 0, 5.0, 45.0, 0.0, 3)
    same_dear = ((1, 0), 10.0, 0, 5.0, 21.0, 0.0, 3)
    assert mip_routes.undominated([early, same_dear], math.inf, False) == [early]
    assert mip_routes.undominated([early, late_cheap], math.inf, False) == [early, late_cheap]
    assert mip_routes.undominated([early, late_cheap], 0.0, False) == [early, late_cheap]
    assert mip_routes.undominated([early, late_dear], 10.0, False) == [early]  # 45 >= 20 + 10 * 2
    assert mip_routes.undominated([early, late_dear], 20.0, False) == [early, late_dear]
    farther = ((1, 0), 12.0, 0, 9.0, 45.0, 0.0, 3)
    assert mip_routes.undominated([early, farther], 10.0, True) == [early]
    shorter = ((1, 0), 12.0, 0, 1.0, 45.0, 0.0, 3)
    assert mip_routes.undominated([early, shorter], 10.0, True) == [early, shorter]
