"""Large legal inputs (issue 9): caps, key-node distances made as needed, the rule in O(n (P + log n)).

The design these tests hold, by shapes and counts (no timings):

- compiling builds no distance at all; a read makes one row of K entries (K key nodes), never a
  matrix over the map's nodes (a 202,500-cell grid: rows of K, not of 202,500);
- the rows equal scipy's Dijkstra over the whole map (breadth-first rows on unit maps, both of
  their depth methods), euclidean distances equal the formula the format uses;
- reachability is checked without distances and names the field; every size cap names itself;
- the rule plan is the old O(n^2) rule's plan, reads at most one row per key node, and a passed
  deadline places the remaining tasks without distance scans;
- the n x n solvers fall back to the rule plan above their size; past the deadline a solver that
  still needs a row ends ``unknown`` (exit 4) instead of running on.
"""

from __future__ import annotations

import heapq
import itertools
import time

import numpy as np
import pytest

from hybrid_sched import schema
from hybrid_sched.compiled import FAST_DENSE_KEYS, KeyDistances, compile_instance
from hybrid_sched.errors import InvalidInstanceError
from hybrid_sched.evaluator import evaluate, serve
from hybrid_sched.instance import parse_instance, read_instance
from solvers import Budget, get_solver
from solvers.guard import solve_within
from solvers.rule import MAX_FULL_TASKS, dispatch_shortest_first

FORMAT = "hybrid-sched/instance@1"


def _doc(mp: dict, starts: list[str], ends: list[tuple[str, str]], name: str = "large") -> dict:
    return {"format": FORMAT, "name": name, "map": mp,
            "agvs": [{"id": f"a{i}", "start": s} for i, s in enumerate(starts)],
            "tasks": [{"id": f"t{j}", "pickup": p, "delivery": d, "release": float(j % 7)}
                      for j, (p, d) in enumerate(ends)]}


def _grid_doc(h: int, w: int, rng: np.random.Generator, num_tasks: int, num_agvs: int = 3) -> dict:
    free = np.ones((h, w), dtype=bool)
    free[::2, ::2] = rng.random(((h + 1) // 2, (w + 1) // 2)) > 0.3  # blocked cells never touch
    rows = ["".join("." if f else "@" for f in row) for row in free]
    cells = np.flatnonzero(free.ravel())

    def pick() -> str:
        c = int(rng.choice(cells))
        return f"r{c // w}c{c % w}"

    return _doc({"grid": rows}, [pick() for _ in range(num_agvs)], [(pick(), pick()) for _ in range(num_tasks)])


def _graph_doc(n: int, rng: np.random.Generator, num_tasks: int, one_way: float = 0.3) -> dict:
    """A ring (both ways: strongly connected) plus random chords, some one-way, random lengths."""
    nodes = [{"id": f"n{i}", "x": float(i % 50), "y": float(i // 50)} for i in range(n)]
    edges = [{"from": f"n{i}", "to": f"n{(i + 1) % n}", "length": float(rng.uniform(1, 5))} for i in range(n)]
    for _ in range(2 * n):
        a, b = rng.integers(n, size=2)
        if a != b:
            edges.append({"from": f"n{a}", "to": f"n{b}", "length": float(rng.uniform(1, 20)),
                          "bidirectional": bool(rng.random() > one_way)})
    ids = [f"n{i}" for i in rng.integers(n, size=2 * num_tasks + 3)]
    return _doc({"nodes": nodes, "edges": edges}, ids[:3], list(zip(ids[3::2], ids[4::2])))


def _full_dijkstra(ci) -> np.ndarray:
    from scipy.sparse.csgraph import dijkstra

    g = ci.map_graph
    cols = np.array([g.index(k) for k in ci.key_nodes])
    return dijkstra(g.csr, directed=True, indices=cols)[:, cols]


# --- key-node distances made as needed ---------------------------------------------


def test_a_202500_cell_grid_compiles_without_any_distance_and_reads_rows_of_key_length():
    rng = np.random.default_rng(0)
    ci = compile_instance(parse_instance(_grid_doc(450, 450, rng, num_tasks=40), "big-grid"))
    d = ci.dist
    k = len(ci.key_nodes)
    assert isinstance(d, KeyDistances) and d.shape == (k, k)
    assert ci.map_graph.num_nodes == 450 * 450
    assert d.rows_made == 0  # reachability was checked without distances
    a, p = int(ci.agv_start[0]), int(ci.pickup[0])
    assert d[a, p] == d[p, a]  # undirected: one row answers both
    assert d.rows_made == 1
    assert all(r.shape == (k,) for r in d._rows.values())  # K entries per row, not the map's 202,500
    assert len(ci.fast.pickup) == 40


def test_rows_equal_dijkstra_over_the_whole_map_on_directed_weighted_graphs():
    for seed in range(4):
        rng = np.random.default_rng(seed)
        ci = compile_instance(parse_instance(_graph_doc(300, rng, num_tasks=25), f"g{seed}"))
        assert not ci.dist.symmetric
        want = _full_dijkstra(ci)
        k = len(ci.key_nodes)
        np.testing.assert_array_equal(np.asarray(ci.dist), want)
        idx = rng.integers(k, size=(7, 5))
        np.testing.assert_array_equal(ci.dist[idx, idx[:1]], want[idx, idx[:1]])  # broadcast (7, 5) x (1, 5)
        np.testing.assert_array_equal(ci.dist[np.ix_(ci.delivery, ci.pickup)], want[np.ix_(ci.delivery, ci.pickup)])
        assert ci.dist[3, :].shape == (k,) and ci.dist[:, 2].shape == (k,)
        np.testing.assert_array_equal(ci.dist[:, 2], want[:, 2])


@pytest.mark.parametrize("size,tasks", [(60, 4), (12, 60)])  # few targets: chain walk; many: pointer doubling
def test_breadth_first_rows_equal_dijkstra_on_grids(size, tasks):
    rng = np.random.default_rng(size)
    ci = compile_instance(parse_instance(_grid_doc(size, size, rng, num_tasks=tasks), "grid"))
    assert ci.map_graph.unit and ci.dist.symmetric
    np.testing.assert_array_equal(np.asarray(ci.dist), _full_dijkstra(ci))


def test_euclidean_distances_are_the_format_formula_on_demand():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1e3, 1e3, (2 * FAST_DENSE_KEYS + 10, 2))
    nodes = [{"id": f"p{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]
    ends = [(f"p{2 * j}", f"p{2 * j + 1}") for j in range(FAST_DENSE_KEYS + 5)]
    ci = compile_instance(parse_instance(_doc({"metric": "euclidean", "nodes": nodes}, ["p0"], ends), "e"))
    xy = np.array([[nd["x"], nd["y"]] for nd in nodes])[[int(k[1:]) for k in ci.key_nodes]]
    i, j = rng.integers(len(ci.key_nodes), size=(2, 500))
    want = np.sqrt(((xy[i] - xy[j]) ** 2).sum(axis=1))  # the old dense matrix's formula, bit for bit
    np.testing.assert_array_equal(ci.dist[i, j], want)
    assert [ci.dist[int(a), int(b)] for a, b in zip(i[:20], j[:20])] == want[:20].tolist()
    # above FAST_DENSE_KEYS key nodes the evaluator reads pairs, not a K x K list
    assert not isinstance(ci.fast.dist, list)
    ev = evaluate(ci, dispatch_shortest_first(ci))
    assert ev.num_unserved == 0 and np.isfinite(ev.objective)


# --- validation without distances, caps ---------------------------------------------


def test_unreachable_key_node_on_a_large_grid_names_the_field():
    rows = ["." * 300 for _ in range(300)]
    rows[150] = "@" * 300  # a wall: two halves
    doc = _doc({"grid": rows}, ["r0c0"], [("r10c10", "r299c5")])
    with pytest.raises(InvalidInstanceError) as exc:
        compile_instance(parse_instance(doc, "walled"), source="walled")
    assert str(exc.value) == ("walled: map: node 'r299c5' (tasks[0].delivery) is unreachable from node 'r0c0' "
                              "(agvs[0].start); all starts, pickups and deliveries must be mutually reachable")


def test_one_way_unreachable_pair_is_named_in_key_order():
    nodes = [{"id": c, "x": float(i), "y": 0.0} for i, c in enumerate("ABC")]
    edges = [{"from": "A", "to": "B", "bidirectional": False}, {"from": "B", "to": "C"}]
    with pytest.raises(InvalidInstanceError, match=r"node 'A' \(agvs\[0\]\.start\) is unreachable from node 'B' "
                                                   r"\(tasks\[0\]\.pickup\)"):
        compile_instance(parse_instance(_doc({"nodes": nodes, "edges": edges}, ["A"], [("B", "C")]), "ow"))


@pytest.mark.parametrize("field,cap", [("tasks", schema.MAX_TASKS), ("agvs", schema.MAX_AGVS),
                                       ("map.nodes", schema.MAX_NODES), ("map.edges", schema.MAX_EDGES)])
def test_a_count_above_its_cap_is_refused_naming_the_cap(field, cap):
    doc = _doc({"nodes": [{"id": "A", "x": 0.0, "y": 0.0}, {"id": "B", "x": 1.0, "y": 0.0}],
                "edges": [{"from": "A", "to": "B"}]}, ["A"], [("A", "B")])
    item = {"tasks": {"id": "t", "pickup": "A", "delivery": "B"}, "agvs": {"id": "a", "start": "A"},
            "map.nodes": {"id": "A", "x": 0.0, "y": 0.0}, "map.edges": {"from": "A", "to": "B"}}[field]
    holder = doc["map"] if field.startswith("map.") else doc
    holder[field.split(".")[-1]] = [item] * (cap + 1)  # the same (bad) entry: counted before it is checked
    with pytest.raises(InvalidInstanceError) as exc:
        parse_instance(doc, "over.json")
    assert str(exc.value).startswith(f"over.json: {field}: {cap + 1:,} ")
    assert f"above the cap of {cap:,}" in str(exc.value)


def test_a_grid_above_the_cell_cap_is_refused_naming_the_cap():
    side = int(np.ceil(np.sqrt(schema.MAX_GRID_CELLS + 1)))
    doc = _doc({"grid": ["." * side] * side}, ["r0c0"], [("r0c1", "r1c0")])
    cap = rf"map\.grid: .* above the cap of {schema.MAX_GRID_CELLS:,} grid cells"
    with pytest.raises(InvalidInstanceError, match=cap):
        parse_instance(doc, "cells")


def test_a_file_above_the_size_cap_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "huge.json"
    with path.open("wb") as fh:  # sparse: no data written, only the size
        fh.truncate(schema.MAX_INSTANCE_BYTES + 1)
    with pytest.raises(InvalidInstanceError, match=rf"larger than the cap of {schema.MAX_INSTANCE_BYTES:,} bytes"):
        read_instance(path)


# --- the rule: grouped by pickup node, interruptible ----------------------------------


def _old_rule(ci):
    """The rule as it was: a scan of every pending task per decision (O(n^2)), the oracle."""
    dist = np.asarray(ci.dist)
    pending = set(range(ci.num_tasks))
    routes = [[] for _ in range(ci.num_agvs)]
    pos, pickup, delivery = ci.agv_start.tolist(), ci.pickup.tolist(), ci.delivery.tolist()
    release = ci.release.tolist()
    free = [(a.available_at, i) for i, a in enumerate(ci.instance.agvs)]
    heapq.heapify(free)
    while pending:
        t, a = heapq.heappop(free)
        here = pos[a]
        j = min(pending, key=lambda j: (dist[here, pickup[j]], release[j], j))
        pending.remove(j)
        routes[a].append(j)
        done = serve(ci, a, t, here, j)[3]
        pos[a] = delivery[j]
        heapq.heappush(free, (done, a))
    return tuple(tuple(r) for r in routes)


def test_the_grouped_rule_gives_the_old_rules_plan():
    from hybrid_sched.generate import GeneratorConfig, generate_instance

    for kind in ("warehouse", "graph", "euclidean"):
        for seed in range(3):
            for nodes in (4, 30):  # few pickup nodes (many ties in a group) and many
                cfg = GeneratorConfig(map=kind, num_tasks=70, num_agvs=4, seed=seed, num_nodes=nodes)
                ci = compile_instance(parse_instance(generate_instance(cfg), f"{kind}-{seed}"))
                assert dispatch_shortest_first(ci) == _old_rule(ci), (kind, seed, nodes)


def test_the_rule_on_many_tasks_over_few_nodes_reads_one_row_per_node():
    rng = np.random.default_rng(5)
    doc = _graph_doc(3, rng, num_tasks=3_000, one_way=0.0)
    ci = compile_instance(parse_instance(doc, "three"))
    routes = dispatch_shortest_first(ci)
    assert sum(map(len, routes)) == 3_000
    assert ci.dist.rows_made <= len(ci.key_nodes) <= 3


def test_a_passed_deadline_places_every_task_in_release_order_without_scans():
    rng = np.random.default_rng(6)
    ci = compile_instance(parse_instance(_graph_doc(40, rng, num_tasks=300), "cut"))
    stats: dict = {}
    routes = dispatch_shortest_first(ci, deadline=time.monotonic() - 1.0, stats=stats)
    assert stats["rule_cut_after"] == 0
    assert sorted(j for r in routes for j in r) == list(range(300))
    firsts = sorted((r[0] for r in routes if r), key=lambda j: (ci.release[j], j))
    order = sorted(range(300), key=lambda j: (ci.release[j], j))
    assert firsts == order[:len(firsts)]  # the first m tasks by release went first


# --- every solver within the limit -----------------------------------------------------


@pytest.fixture(scope="module")
def many_tasks():
    rng = np.random.default_rng(7)
    ci = compile_instance(parse_instance(_graph_doc(3, rng, num_tasks=MAX_FULL_TASKS + 1, one_way=0.0), "many"))
    return ci, dispatch_shortest_first(ci)


@pytest.mark.parametrize("name", ["ga", "ls", "routing", "rl", "hybrid"])
def test_solvers_above_their_size_return_the_rule_plan_and_say_so(name, many_tasks):
    ci, rule_routes = many_tasks
    sol = get_solver(name).solve(ci, Budget(time_limit_s=30.0), seed=0)
    assert sol.stats["fallback"] == "rule"
    assert "tasks" in sol.stats["fallback_reason"]
    assert sol.routes == rule_routes
    assert sol.status == "feasible"


def test_a_solver_still_needing_distances_after_the_deadline_ends_unknown():
    rng = np.random.default_rng(8)
    ci = compile_instance(parse_instance(_grid_doc(80, 80, rng, num_tasks=30), "late"))
    sol = solve_within(get_solver("rule"), ci, Budget(time_limit_s=0.0, deadline=time.monotonic() - 10.0))
    assert sol.status == "unknown" and sol.evaluation is None and sol.exit_code == 4
    assert "time limit" in sol.stats["distances"]
    assert ci.dist.deadline is None  # unbound again afterwards


def test_node_paths_are_shortest_and_follow_edges_on_a_grid():
    rng = np.random.default_rng(9)
    ci = compile_instance(parse_instance(_grid_doc(40, 40, rng, num_tasks=6), "paths"))
    g = ci.map_graph
    key = {k: i for i, k in enumerate(ci.key_nodes)}
    for t in ci.instance.tasks:
        path = ci.path(t.pickup, t.delivery)
        assert path[0] == t.pickup and path[-1] == t.delivery
        assert all(g.edge_length(u, v) == 1.0 for u, v in itertools.pairwise(path))
        assert len(path) - 1 == ci.dist[key[t.pickup], key[t.delivery]]


def test_path_length_names_the_first_step_that_is_no_edge():
    rows = ["....", ".@..", "...."]
    ci = compile_instance(parse_instance(_doc({"grid": rows}, ["r0c0"], [("r0c3", "r2c0")]), "small"))
    g = ci.map_graph
    assert g.path_length(["r0c0", "r0c1", "r0c1", "r0c2"]) == (2.0, None)  # a repeated node counts 0
    assert g.path_length(["r0c0", "r0c1", "r1c1"]) == (1.0, ("r0c1", "r1c1"))  # into a blocked cell
    assert g.path_length(["r0c0", "r0c2"]) == (0.0, ("r0c0", "r0c2"))  # not neighbours
    assert g.path_length(["r0c0", "r01c0"]) == (0.0, ("r0c0", "r01c0"))  # not a cell id
    assert g.path_length(["r0c3", "r0c4"]) == (0.0, ("r0c3", "r0c4"))  # off the grid
    nodes = [{"id": c, "x": float(i), "y": 0.0} for i, c in enumerate("ABC")]
    edges = [{"from": "A", "to": "B", "length": 2.0, "bidirectional": False}, {"from": "B", "to": "C"},
             {"from": "C", "to": "A"}]
    gi = compile_instance(parse_instance(_doc({"nodes": nodes, "edges": edges}, ["A"], [("B", "C")]), "g")).map_graph
    assert gi.path_length(["A", "B", "C"]) == (3.0, None)
    assert gi.path_length(["B", "A"]) == (0.0, ("B", "A"))  # one way
