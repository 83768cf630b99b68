"""The executor (hybrid_sched.execute): collision-free timed paths from task orders, or conflicts reported.

Every execution is held against the project's checks (find_conflicts, path_problems) and against
the outside checker of tests/conflict_checker.py (its own code), on random grid and graph
instances with every clearance, differing speeds, release times, return_to_start; a blocked
corridor is resolved through a siding, or reported unresolved when there is none, never
colliding silently.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate, evaluate_executed
from hybrid_sched.execute import execute, replan
from hybrid_sched.instance import parse_instance
from hybrid_sched.reservations import Reservations
from hybrid_sched.solution import build_solution, solution_to_dict
from hybrid_sched.timed import find_conflicts, path_problems

TESTS = Path(__file__).resolve().parents[1]


def _checker_module():
    """tests/conflict_checker.py, loaded by path (the tests run with --import-mode=importlib)."""
    name = "conflict_checker"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, TESTS / "conflict_checker.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


outside = _checker_module()


def _grid_doc(rng: np.random.Generator, h: int, w: int, m: int, n: int) -> dict:
    """A random grid with blocked cells away from a free border ring; starts and task nodes on free cells."""
    rows = [["."] * w for _ in range(h)]
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if rng.random() < 0.25:
                rows[r][c] = "@"
    free = [(r, c) for r in range(h) for c in range(w) if rows[r][c] == "."]
    cells = [free[i] for i in rng.choice(len(free), size=2 * n, replace=True)]
    starts = [free[i] for i in rng.choice(len(free), size=m, replace=False)]
    task_nodes = [f"r{r}c{c}" for r, c in cells]
    return {
        "map": {"grid": ["".join(row) for row in rows]},
        "starts": [f"r{r}c{c}" for r, c in starts],
        "task_nodes": task_nodes,
    }


def _graph_doc(rng: np.random.Generator, k: int, m: int, n: int) -> dict:
    """A random connected graph: a ring of ``k`` nodes with chords, random lengths, one one-way chord."""
    nodes = [{"id": f"n{i}", "x": float(np.cos(2 * np.pi * i / k) * 10), "y": float(np.sin(2 * np.pi * i / k) * 10)}
             for i in range(k)]
    edges = [{"from": f"n{i}", "to": f"n{(i + 1) % k}", "length": float(rng.uniform(1.0, 3.0))} for i in range(k)]
    for _ in range(k // 2):
        a, b = rng.choice(k, size=2, replace=False)
        if abs(int(a) - int(b)) not in (1, k - 1):
            edges.append({"from": f"n{a}", "to": f"n{b}", "length": float(rng.uniform(1.0, 6.0))})
    edges[-1]["bidirectional"] = False
    starts = [f"n{i}" for i in rng.choice(k, size=m, replace=False)]
    task_nodes = [f"n{i}" for i in rng.integers(0, k, size=2 * n)]
    return {"map": {"nodes": nodes, "edges": edges}, "starts": starts, "task_nodes": task_nodes}


def _instance(base: dict, rng: np.random.Generator, *, clearance: float, speeds: bool, back: bool) -> dict:
    n = len(base["task_nodes"]) // 2
    return {
        "format": "hybrid-sched/instance@1",
        "name": "exec-test",
        "map": base["map"],
        "agvs": [{"id": f"a{i}", "start": s, "speed": float(rng.choice([0.5, 1.0, 1.5])) if speeds else 1.0,
                  "available_at": float(rng.choice([0.0, 0.0, 2.5]))} for i, s in enumerate(base["starts"])],
        "tasks": [{"id": f"t{j}", "pickup": base["task_nodes"][2 * j], "delivery": base["task_nodes"][2 * j + 1],
                   "release": float(rng.uniform(0, 20)), "pickup_service": float(rng.choice([0.0, 1.0, 2.5])),
                   "delivery_service": float(rng.choice([0.0, 1.5]))} for j in range(n)],
        "constraints": {"conflicts": "avoid", "clearance": clearance, "return_to_start": back},
    }


def _random_routes(rng: np.random.Generator, m: int, n: int) -> list[list[int]]:
    routes: list[list[int]] = [[] for _ in range(m)]
    for j in rng.permutation(n):
        routes[int(rng.integers(0, m))].append(int(j))
    return routes


def _check_collision_free(doc: dict, routes) -> None:
    """Executed, the orders have no conflict, keep every path rule, and the outside checker agrees."""
    ci = compile_instance(parse_instance(doc))
    ex = execute(ci, routes, seed=1)
    assert ex.unresolved == []
    assert find_conflicts(ci, ex.paths) == []
    assert path_problems(ci, routes, ex) == []
    sol = build_solution(ci, "test", routes, None, execution=ex)
    assert sol.status == "feasible"
    assert sol.evaluation.metrics["conflicts"] == 0
    assert sol.evaluation.metrics["execution_delay"] >= -1e-9
    file = solution_to_dict(ci, sol)
    assert outside.conflicts(doc, file) == []
    assert outside.check(doc, file) == []


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("clearance", [0.5, 1.0, 2.5])
def test_random_grids_are_collision_free(seed, clearance):
    """Grid maps: every clearance, differing speeds on odd seeds, return_to_start on seeds 2 and 3."""
    rng = np.random.default_rng(seed * 10 + int(clearance * 2))
    base = _grid_doc(rng, 6, 7, m=4, n=8)
    doc = _instance(base, rng, clearance=clearance, speeds=seed % 2 == 1, back=seed >= 2)
    _check_collision_free(doc, _random_routes(rng, 4, 8))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("clearance", [0.5, 1.0, 3.0])
def test_random_graphs_are_collision_free(seed, clearance):
    """Graph maps with weighted lanes and a one-way chord: every clearance, speeds, return_to_start."""
    rng = np.random.default_rng(100 + seed * 10 + int(clearance * 2))
    base = _graph_doc(rng, 10, m=3, n=6)
    doc = _instance(base, rng, clearance=clearance, speeds=seed % 2 == 0, back=seed % 2 == 1)
    _check_collision_free(doc, _random_routes(rng, 3, 6))


def test_crowded_grid_every_agv_busy():
    """A small open grid with as many AGVs as fit a row, each with tasks: still collision-free."""
    rng = np.random.default_rng(7)
    doc = _instance({"map": {"grid": ["......", "......", "......", "......"]},
                     "starts": [f"r0c{c}" for c in range(6)],
                     "task_nodes": [f"r{r}c{c}" for r, c in rng.integers(0, [4, 6], size=(24, 2))]},
                    rng, clearance=1.0, speeds=False, back=False)
    _check_collision_free(doc, [[2 * a, 2 * a + 1] for a in range(6)])


def _corridor(siding: bool) -> dict:
    """Four nodes in a row; two AGVs at the ends must pass each other (a siding at n1 makes it possible)."""
    nodes = [{"id": f"n{i}", "x": float(i), "y": 0.0} for i in range(4)]
    edges = [{"from": f"n{i}", "to": f"n{i + 1}"} for i in range(3)]
    if siding:
        nodes.append({"id": "s", "x": 1.0, "y": 1.0})
        edges.append({"from": "n1", "to": "s"})
    return {
        "format": "hybrid-sched/instance@1",
        "name": "corridor",
        "map": {"nodes": nodes, "edges": edges},
        "agvs": [{"id": "left", "start": "n0"}, {"id": "right", "start": "n3"}],
        "tasks": [{"id": "east", "pickup": "n2", "delivery": "n3"}, {"id": "west", "pickup": "n1", "delivery": "n0"}],
        "constraints": {"conflicts": "avoid"},
    }


def test_corridor_with_a_siding_is_resolved():
    """Two AGVs that must pass each other: one waits in the siding, no conflict."""
    _check_collision_free(_corridor(True), [[0], [1]])


def test_blocked_corridor_is_reported_unresolved():
    """No way to pass: the execution reports its conflicts (the same ones find_conflicts sees), status unknown."""
    doc = _corridor(False)
    ci = compile_instance(parse_instance(doc))
    ex = execute(ci, [[0], [1]])
    assert ex.unresolved
    assert ex.unresolved == find_conflicts(ci, ex.paths)
    assert ex.stats["fallbacks"] >= 1
    assert path_problems(ci, [[0], [1]], ex) == []  # the paths keep the rules; only the conflicts remain
    sol = build_solution(ci, "test", [[0], [1]], None, execution=ex)
    assert sol.status == "unknown"
    assert any(v.constraint == "conflict" for v in sol.evaluation.violations)
    assert sorted(outside.conflicts(doc, solution_to_dict(ci, sol))) == sorted(
        (c.kind, c.agvs, c.node if c.kind == "node" else c.edge, c.times) for c in ex.unresolved)


def test_past_deadline_returns_paths_and_their_conflicts():
    """With the deadline already passed nothing is planned against the others; every rule holds, conflicts listed."""
    rng = np.random.default_rng(3)
    base = _grid_doc(rng, 5, 6, m=4, n=8)
    doc = _instance(base, rng, clearance=1.0, speeds=False, back=False)
    ci = compile_instance(parse_instance(doc))
    routes = _random_routes(rng, 4, 8)
    ex = execute(ci, routes, deadline=time.monotonic() - 1.0)
    assert ex.stats["timed_out"] and ex.stats["fallbacks"] == 4
    assert path_problems(ci, routes, ex) == []
    assert ex.unresolved == find_conflicts(ci, ex.paths)


def test_one_agv_keeps_the_earliest_timetable():
    """Alone on the map an AGV is never delayed: executed task times equal the earliest timetable's."""
    rng = np.random.default_rng(5)
    base = _grid_doc(rng, 6, 6, m=1, n=5)
    doc = _instance(base, rng, clearance=1.0, speeds=True, back=True)
    ci = compile_instance(parse_instance(doc))
    routes = [list(range(5))]
    ex = execute(ci, routes)
    ev, ideal = evaluate_executed(ci, routes, ex), evaluate(ci, routes)
    assert np.allclose(ev.completion, ideal.completion)
    assert ev.metrics["execution_delay"] == pytest.approx(0.0, abs=1e-9)
    assert ex.paths[0][-1].node == doc["agvs"][0]["start"]


def test_reservations_edge_rules():
    """The table's departure rule: a head-on run waits until the other arrived; overtaking a slower run is refused."""
    table = Reservations(1.0, 4)
    table.add_run(1, 0, 2.0, 4.0, agv=0)  # 1 -> 0 over (2, 4)
    assert table.earliest_departure(0, 1, 0.0, 10.0, 2.0) == 0.0  # (0, 2) touches (2, 4) only at the end
    assert table.earliest_departure(0, 1, 1.0, 10.0, 2.0) == 4.0  # (1, 3) overlaps: leave at 4
    table.add_run(2, 3, 0.0, 10.0, agv=1)  # a slow run 2 -> 3 over (0, 10)
    assert table.earliest_departure(2, 3, 1.0, 20.0, 2.0) == 8.0  # arriving before 10 would overtake it
    assert table.earliest_departure(2, 3, 1.0, 5.0, 2.0) is None


@pytest.mark.parametrize("seed", range(3))
def test_replan_keeps_the_others_and_stays_collision_free(seed):
    """Re-planning the AGVs whose orders changed keeps every other path and leaves no conflict."""
    rng = np.random.default_rng(40 + seed)
    doc = _instance(_grid_doc(rng, 6, 7, m=4, n=8), rng, clearance=1.0, speeds=seed == 1, back=seed == 2)
    ci = compile_instance(parse_instance(doc))
    routes = _random_routes(rng, 4, 8)
    base = execute(ci, routes)
    moved = [list(r) for r in routes]
    donor = max(range(4), key=lambda a: len(moved[a]))
    moved[(donor + 1) % 4].append(moved[donor].pop())
    ex = replan(ci, moved, base, [donor, (donor + 1) % 4])
    assert ex is not None and ex.unresolved == []
    assert find_conflicts(ci, ex.paths) == []
    assert path_problems(ci, moved, ex) == []
    for a in range(4):
        if a not in (donor, (donor + 1) % 4):
            assert ex.paths[a] == base.paths[a]


def test_ring_where_two_agvs_end_at_one_node_is_resolved():
    """benchmarks/conflicts-eval's executor-repro-2: the AGV done first parks off the node the other still needs."""
    ring = [(f"n{i}", f"n{(i + 1) % 10}", 1.0) for i in range(10)]
    doc = {
        "format": "hybrid-sched/instance@1",
        "name": "ring",
        "map": {"nodes": [{"id": f"n{i}", "x": float(i % 4), "y": float(i // 4)} for i in range(10)],
                "edges": [{"from": u, "to": v, "length": w} for u, v, w in ring]
                + [{"from": "n0", "to": "n5", "length": 2.0}, {"from": "n2", "to": "n7"},
                   {"from": "n8", "to": "n3", "bidirectional": False}]},
        "agvs": [{"id": "a0", "start": "n0", "speed": 0.5}, {"id": "a1", "start": "n7", "speed": 0.5},
                 {"id": "a2", "start": "n1", "speed": 2.0}],
        "tasks": [{"id": "t0", "pickup": "n0", "delivery": "n2"}, {"id": "t1", "pickup": "n0", "delivery": "n4"},
                  {"id": "t2", "pickup": "n0", "delivery": "n0"}, {"id": "t3", "pickup": "n9", "delivery": "n0"}],
        "constraints": {"conflicts": "avoid", "clearance": 0.5},
    }
    _check_collision_free(doc, [[0], [3], [1, 2]])
