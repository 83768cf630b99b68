"""The local search: never worse than its input, keeps valid plans valid, stops at the deadline, reproducible."""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
import pytest

import solvers.local_search as ls
from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from solvers.base import Budget
from solvers.local_search import LocalSearchSolver, improve
from solvers.registry import get_solver
from solvers.rule import dispatch_shortest_first

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "instances" / "tiny"
TINY_OPTIMA = {r["instance"]: r for r in csv.DictReader((TINY / "optima.csv").open())}
FEASIBLE_TINY = sorted(name for name, r in TINY_OPTIMA.items() if r["status"] == "optimal")
FAR = 1e9  # a deadline that never comes: the iteration cap stops the search


def _generated(num_tasks: int, num_agvs: int, seed: int, **kw):
    cfg = GeneratorConfig(map="warehouse", num_tasks=num_tasks, num_agvs=num_agvs, seed=seed, **kw)
    return compile_instance(parse_instance(generate_instance(cfg), "<generated>"))


def _key(ci, routes):
    ev = evaluate(ci, routes)
    return len(ev.violations), ev.objective


def _random_plan(ci, rng, unserved: int = 0):
    order = rng.permutation(ci.num_tasks)[: ci.num_tasks - unserved]
    agv = rng.integers(0, ci.num_agvs, size=len(order))
    return tuple(tuple(int(t) for t, a in zip(order, agv) if a == b) for b in range(ci.num_agvs))


def _no_worse(after, before):
    return after[0] < before[0] or (after[0] == before[0] and after[1] <= before[1] * (1 + 1e-12) + 1e-12)


def test_reaches_every_tiny_optimum():
    """From the rule plan, 40 scored batches (seed 0) reach the brute-force optimum of every feasible tiny instance."""
    assert len(FEASIBLE_TINY) >= 20
    for name in FEASIBLE_TINY:
        ci = load_instance(TINY / f"{name}.json")
        routes = improve(ci, dispatch_shortest_first(ci), FAR, np.random.default_rng(0), max_iters=40)
        ev = evaluate(ci, routes)
        opt = float(TINY_OPTIMA[name]["optimal_objective"])
        assert ev.is_valid, name
        assert ev.objective == pytest.approx(opt, rel=1e-9), name


@pytest.mark.parametrize("num_tasks,num_agvs,seed,unserved", [(8, 3, 1, 0), (30, 4, 2, 3), (160, 8, 3, 0)])
def test_never_worse_than_the_input(num_tasks, num_agvs, seed, unserved):
    """From random plans (some with unserved tasks) the key (violations, objective) never gets worse."""
    ci = _generated(num_tasks, num_agvs, seed)
    rng = np.random.default_rng(seed)
    for trial in range(2):
        start = _random_plan(ci, rng, unserved)
        stats: dict = {}
        out = improve(ci, start, FAR, np.random.default_rng(trial), stats=stats, max_iters=25)
        before, after = _key(ci, start), _key(ci, out)
        assert _no_worse(after, before)
        assert stats["batches"] <= 25
        assert stats["best_objective"] == pytest.approx(after[1], rel=1e-9)
        assert stats["input_objective"] == pytest.approx(before[1], rel=1e-9)
        if unserved:  # the unserved tasks are inserted: fewer violations
            assert after[0] < before[0]
        else:
            assert after[1] < before[1]  # a random plan is far from a local optimum


def test_every_move_kind_is_tried_and_perturbation_happens():
    ci = _generated(10, 3, 5)
    stats: dict = {}
    improve(ci, dispatch_shortest_first(ci), FAR, np.random.default_rng(0), stats=stats, max_iters=60)
    for name in ls.MOVES:
        assert stats[f"tried_{name}"] > 0, name
    assert stats["perturbations"] > 0 and stats["local_optima"] > 0


@pytest.mark.parametrize("num_tasks,num_agvs", [(9, 3), (60, 6)])
def test_same_seed_same_result(num_tasks, num_agvs):
    """With an iteration cap the search is reproducible (enumerated and sampled neighbourhoods)."""
    ci = _generated(num_tasks, num_agvs, 7)
    start = dispatch_shortest_first(ci)
    runs = []
    for _ in range(2):
        stats: dict = {}
        routes = improve(ci, start, FAR, np.random.default_rng(3), stats=stats, max_iters=30)
        runs.append((routes, stats["evaluations"], stats["best_objective"]))
    assert runs[0] == runs[1]


def test_a_past_deadline_returns_the_input_without_scoring():
    ci = _generated(20, 3, 8)
    start = _random_plan(ci, np.random.default_rng(0))
    stats: dict = {}
    out = improve(ci, start, time.monotonic() - 1.0, np.random.default_rng(0), stats=stats)
    assert out == start
    assert stats["batches"] == 0


def test_stop_ends_the_search_and_on_best_sees_each_new_best():
    """``stop`` ends the search before the next batch (as the deadline does); ``on_best`` is given every new best,
    the last of them being the plan returned."""
    ci = _generated(12, 3, 9)
    start = dispatch_shortest_first(ci)
    seen: list = []
    stats: dict = {}
    out = improve(ci, start, FAR, np.random.default_rng(1), stats=stats, max_iters=40, on_best=seen.append)
    assert seen and seen[-1] == out and stats["improvements"] == len(seen)
    assert all(_key(ci, b) < _key(ci, a) for a, b in zip(seen, seen[1:]))
    batches = {"n": 0}

    def stop() -> bool:
        batches["n"] += 1
        return batches["n"] > 5

    stats = {}
    out = improve(ci, start, FAR, np.random.default_rng(1), stats=stats, stop=stop)
    assert 0 < stats["batches"] <= 5  # stop is asked before every batch
    assert _no_worse(_key(ci, out), _key(ci, start))


def test_no_batch_starts_after_the_deadline(monkeypatch):
    """Under a fake clock (each reading 1 ms later) every batch is sized to end before the deadline."""
    fake = {"t": 0.0}

    def clock():
        fake["t"] += 1e-3
        return fake["t"]

    started: list[tuple[float, int]] = []
    real = ls.batch_evaluate

    def spy(ci, order, agv):
        started.append((fake["t"], len(order)))
        fake["t"] += 2e-3 + 1e-4 * len(order)  # the cost model of a batch
        return real(ci, order, agv)

    monkeypatch.setattr(ls, "_now", clock)
    monkeypatch.setattr(ls, "batch_evaluate", spy)
    ci = _generated(40, 4, 9)
    deadline = 0.5
    out = improve(ci, dispatch_shortest_first(ci), deadline, np.random.default_rng(0))
    assert len(started) > 3
    assert all(t < deadline for t, _ in started)
    assert fake["t"] < deadline + 0.01  # the last batch ended (nearly) in time
    assert _no_worse(_key(ci, out), _key(ci, dispatch_shortest_first(ci)))


HARD = [name for name in FEASIBLE_TINY if "hard" in name]


@pytest.mark.parametrize("name", HARD)
def test_valid_plans_stay_valid_on_hard_constraint_instances(name):
    """From random valid plans on hard-balance / hard-deadline instances the result is valid and no worse."""
    ci = load_instance(TINY / f"{name}.json")
    rng = np.random.default_rng(1)
    valid = [p for p in (_random_plan(ci, rng) for _ in range(200)) if evaluate(ci, p).is_valid][:3]
    assert valid, name
    for seed, start in enumerate(valid):
        out = improve(ci, start, FAR, np.random.default_rng(seed), max_iters=15)
        ev = evaluate(ci, out)
        assert ev.is_valid
        assert ev.objective <= evaluate(ci, start).objective * (1 + 1e-12)


def test_hard_constraints_repair_then_stay_valid():
    """Hard deadlines and hard balance (25 tasks): the invalid rule plan is repaired, the repaired plan stays valid."""
    ci = _generated(25, 4, 11, deadlines="hard", tightness=(5.0, 10.0), balance="hard", zeta=1.6)
    rule = dispatch_shortest_first(ci)
    assert not evaluate(ci, rule).is_valid
    repaired = improve(ci, rule, FAR, np.random.default_rng(0), max_iters=100)
    assert evaluate(ci, repaired).is_valid
    for seed in (1, 2):
        out = improve(ci, repaired, FAR, np.random.default_rng(seed), max_iters=30)
        ev = evaluate(ci, out)
        assert ev.is_valid
        assert ev.objective <= evaluate(ci, repaired).objective * (1 + 1e-12)


def test_an_invalid_plan_is_repaired_towards_validity():
    """A hard-deadline instance from a plan that breaks deadlines: the number of violations falls."""
    ci = load_instance(TINY / "tiny-07-wh-t4a2-harddue.json")
    rng = np.random.default_rng(0)
    bad = next(p for p in (_random_plan(ci, rng) for _ in range(500)) if not evaluate(ci, p).is_valid)
    out = improve(ci, bad, FAR, np.random.default_rng(0), max_iters=20)
    assert evaluate(ci, out).is_valid


def test_solver_through_the_registry_is_honest():
    ci = load_instance(TINY / "tiny-06-wh-t6a3-paperlike.json")
    solver = get_solver("ls")
    assert isinstance(solver, LocalSearchSolver) and solver.name == "ls"
    sol = solver.solve(ci, Budget(time_limit_s=60.0, iterations=40), seed=0)
    assert sol.status == "feasible" and sol.bound is None
    assert sol.objective == pytest.approx(float(TINY_OPTIMA["tiny-06-wh-t6a3-paperlike"]["optimal_objective"]))
    assert check_solution(ci, solution_to_dict(ci, sol)).problems == ()
    again = solver.solve(ci, Budget(time_limit_s=60.0, iterations=40), seed=0)
    assert again.routes == sol.routes


def test_solver_on_an_infeasible_instance_says_unknown():
    ci = load_instance(TINY / "tiny-23-wh-t2a3-infeasible-balance.json")
    sol = LocalSearchSolver().solve(ci, Budget(time_limit_s=60.0, iterations=10), seed=0)
    assert sol.status == "unknown"
    assert sol.evaluation.violations


@pytest.mark.parametrize("num_tasks,num_agvs,unserved", [(7, 3, 0), (9, 2, 2)])
def test_scores_of_every_neighbour_equal_the_evaluator(num_tasks, num_agvs, unserved):
    """The neighbour encoding (routes rewritten into their tour positions) scores what evaluate() scores."""
    ci = _generated(num_tasks, num_agvs, 13)
    start = _random_plan(ci, np.random.default_rng(4), unserved)
    search = ls.LocalSearch(ci, start, FAR, np.random.default_rng(0))
    search._index()
    changes = [c for c in (search._changes(mv) for mv in search._enumerate()) if c is not None]
    assert len(changes) > 100
    nv, obj, _ = search._score(changes)
    for ch, v, o in zip(changes, nv.tolist(), obj.tolist()):
        plan = search._apply(ch)
        ev = evaluate(ci, [tuple(r) for r in plan[:num_agvs]])
        assert (len(ev.violations), ev.objective) == (v, pytest.approx(o, rel=1e-12))


@pytest.mark.parametrize("num_tasks,num_agvs", [(1, 2), (2, 1), (2, 3)])
def test_one_or_two_tasks(num_tasks, num_agvs):
    ci = _generated(num_tasks, num_agvs, 0)
    start = _random_plan(ci, np.random.default_rng(0))
    out = improve(ci, start, FAR, np.random.default_rng(0), max_iters=30)
    assert _no_worse(_key(ci, out), _key(ci, start))
    assert sorted(t for r in out for t in r) == list(range(num_tasks))
