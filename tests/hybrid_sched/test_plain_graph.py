"""Small graph maps are searched in plain Python (no scipy): the same distances, paths and errors as scipy's.

``PLAIN_GRAPH_MAX_WORK`` puts the graphs of the small suites on plain breadth-first and Dijkstra searches
(start-up: importing ``scipy.sparse.csgraph`` took 0.2 s). Each test builds the same instances both ways
(the threshold set to 0 for scipy's) and compares: every distance row, every node path (a search whose
shortest paths tie is left to scipy), the symmetry flag and the reachability error.
"""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

from hybrid_sched import compiled
from hybrid_sched.compiled import compile_instance
from hybrid_sched.errors import InvalidInstanceError
from hybrid_sched.instance import parse_instance

FORMAT = "hybrid-sched/instance@1"


def _graph_doc(rng: np.random.Generator, n: int, extra: int, *, integer: bool, one_way: float,
               unit: bool = False, ring: bool = True) -> dict:
    """A graph of ``n`` nodes: a two-way ring (when ``ring``) and ``extra`` random arcs (parallel ones,
    loops and one-way ones among them); integer lengths make ties between shortest paths common."""
    nodes = [{"id": f"n{i}", "x": float(rng.integers(0, 9)), "y": float(rng.integers(0, 9))} for i in range(n)]
    pairs = [(i, (i + 1) % n) for i in range(n)] if ring else []
    pairs += [tuple(int(x) for x in rng.integers(0, n, size=2)) for _ in range(extra)]
    edges = []
    for k, (a, b) in enumerate(pairs):
        length = 1.0 if unit else float(rng.integers(1, 4)) if integer else round(float(rng.uniform(0.5, 9)), 3)
        edge = {"from": f"n{a}", "to": f"n{b}", "length": length}
        if k >= n and rng.random() < one_way:
            edge["bidirectional"] = False
        edges.append(edge)
    keys = [f"n{int(i)}" for i in rng.choice(n, size=min(n, 7), replace=False)]
    return {"format": FORMAT, "name": "g", "map": {"nodes": nodes, "edges": edges},
            "agvs": [{"id": "a0", "start": keys[0]}, {"id": "a1", "start": keys[1]}],
            "tasks": [{"id": f"t{j}", "pickup": keys[2 + j], "delivery": keys[(3 + j) % len(keys)]}
                      for j in range(min(3, len(keys) - 2))]}


def _both(doc: dict, monkeypatch):
    """The instance compiled with plain searches and with scipy's (or the two errors)."""
    def build():
        try:
            return compile_instance(parse_instance(doc, "g"), source="g")
        except InvalidInstanceError as exc:
            return exc

    plain = build()
    with monkeypatch.context() as m:
        m.setattr(compiled, "PLAIN_GRAPH_MAX_WORK", 0)
        ref = build()
    return plain, ref


CASES = [(seed, integer, one_way, unit) for seed in range(6) for integer, one_way, unit in
         [(True, 0.0, False), (True, 0.5, False), (False, 0.3, False), (False, 0.0, True), (False, 0.5, True)]]


@pytest.mark.parametrize("seed,integer,one_way,unit", CASES)
def test_plain_graph_searches_are_scipys(seed, integer, one_way, unit, monkeypatch):
    rng = np.random.default_rng(seed)
    doc = _graph_doc(rng, int(rng.integers(6, 25)), int(rng.integers(5, 40)), integer=integer, one_way=one_way,
                     unit=unit)
    plain, ref = _both(doc, monkeypatch)
    if isinstance(ref, InvalidInstanceError):
        assert isinstance(plain, InvalidInstanceError) and str(plain) == str(ref)
        return
    g, rg = plain.map_graph, ref.map_graph
    assert g.plain and not rg.plain
    assert (g.unit, g.symmetric) == (rg.unit, rg.symmetric)
    assert np.array_equal(np.asarray(plain.dist), np.asarray(ref.dist))  # every row, exactly (inf included)
    for a, b in itertools.product(plain.key_nodes, repeat=2):
        assert plain.path(a, b) == ref.path(a, b)
    for source in range(g.num_nodes):  # every search, with predecessors, over all map nodes
        mine, theirs = g.search(source, predecessors=True), rg.search(source, predecessors=True)
        assert all(np.array_equal(x, y) for x, y in zip(mine, theirs))
        assert np.array_equal(g.reached(source), rg.reached(source))
    assert (g.csr != rg.csr).nnz == 0  # made when asked: the same matrix
    for u, v in itertools.product(g.ids[:6], repeat=2):
        assert g.edge_length(u, v) == rg.edge_length(u, v)


@pytest.mark.parametrize("seed", range(12))
def test_plain_reachability_errors_are_scipys(seed, monkeypatch):
    """Sparse one-way graphs without a ring: many are not strongly connected; the same pair is named."""
    rng = np.random.default_rng(100 + seed)
    doc = _graph_doc(rng, 10, 14, integer=False, one_way=0.9, ring=False)
    plain, ref = _both(doc, monkeypatch)
    assert type(plain) is type(ref)
    if isinstance(ref, InvalidInstanceError):
        assert str(plain) == str(ref)


def test_some_cases_tie_and_some_fail():
    """The cases above reach both branches: a search whose shortest paths tie, and an unreachable pair."""
    ties = errors = 0
    for seed, integer, one_way, unit in CASES:
        rng = np.random.default_rng(seed)
        doc = _graph_doc(rng, int(rng.integers(6, 25)), int(rng.integers(5, 40)), integer=integer,
                         one_way=one_way, unit=unit)
        try:
            g = compile_instance(parse_instance(doc, "g")).map_graph
        except InvalidInstanceError:
            errors += 1
            continue
        if not g.unit:
            ties += any(g._plain_dijkstra(s)[2] for s in range(g.num_nodes))
    for seed in range(12):
        doc = _graph_doc(np.random.default_rng(100 + seed), 10, 14, integer=False, one_way=0.9, ring=False)
        try:
            compile_instance(parse_instance(doc, "g"))
        except InvalidInstanceError:
            errors += 1
    assert ties and errors


def test_small_graph_solve_imports_no_scipy():
    """Loading a small graph instance and the rule plan with its node paths: scipy is not imported."""
    doc = _graph_doc(np.random.default_rng(5), 20, 20, integer=False, one_way=0.2)
    code = ("import json, sys; from hybrid_sched.compiled import compile_instance; "
            "from hybrid_sched.instance import parse_instance; from hybrid_sched.solution import solution_to_dict; "
            "from solvers import Budget, get_solver; "
            f"ci = compile_instance(parse_instance(json.loads({repr(__import__('json').dumps(doc))}))); "
            "sol = get_solver('rule').solve(ci, Budget(time_limit_s=5.0)); solution_to_dict(ci, sol); "
            "print(sol.status, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert out.stdout.split()[-1:] == ["False"], (out.stdout, out.stderr)


def _grid_doc(rng: np.random.Generator, h: int, w: int, num_tasks: int, num_agvs: int) -> dict:
    free = rng.random((h, w)) > 0.25
    rows = ["".join("." if f else "@" for f in row) for row in free]
    # the largest 4-connected part, so that every key pair is reachable
    cells = {(r, c) for r in range(h) for c in range(w) if free[r, c]}
    best: set = set()
    while cells:
        part, stack = set(), [cells.pop()]
        while stack:
            r, c = stack.pop()
            part.add((r, c))
            for nb in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if nb in cells:
                    cells.remove(nb)
                    stack.append(nb)
        best = max(best, part, key=len)
    pool = sorted(best)
    picks = [pool[int(i)] for i in rng.choice(len(pool), size=num_agvs + 2 * num_tasks, replace=False)]
    ids = [f"r{r}c{c}" for r, c in picks]
    return {"format": FORMAT, "name": "grid", "map": {"grid": rows},
            "agvs": [{"id": f"a{i}", "start": ids[i]} for i in range(num_agvs)],
            "tasks": [{"id": f"t{j}", "pickup": ids[num_agvs + 2 * j], "delivery": ids[num_agvs + 2 * j + 1]}
                      for j in range(num_tasks)]}


@pytest.mark.parametrize("seed", range(3))
def test_mid_grid_rows_and_paths_are_scipys(seed, monkeypatch):
    """A 50-task grid (above PLAIN_BFS_MAX_WORK): bit-parallel rows and stopping searches, as scipy's."""
    rng = np.random.default_rng(seed)
    doc = _grid_doc(rng, 30 + 4 * seed, 50, num_tasks=50, num_agvs=6)
    ci = compile_instance(parse_instance(doc, "grid"))
    g = ci.map_graph
    assert g.bit_rows and g.plain
    with monkeypatch.context() as m:
        m.setattr(compiled, "PLAIN_GRID_MAX_WORK", 0)
        m.setattr(compiled, "PLAIN_BFS_MAX_WORK", 0)
        ref = compile_instance(parse_instance(doc, "grid"))
    assert not ref.map_graph.plain
    half = np.asarray(ci.dist[: 10])  # some rows first, then the rest
    assert np.array_equal(half, np.asarray(ref.dist[: 10]))
    assert np.array_equal(np.asarray(ci.dist), np.asarray(ref.dist))
    keys = ci.key_nodes
    for a, b in zip(keys, keys[1:] + keys[:1]):
        assert ci.path(a, b) == ref.path(a, b)


def test_stopping_search_paths_are_the_full_searchs():
    """On a small grid (plain rows) the stopping search gives the full search's predecessor chain."""
    rng = np.random.default_rng(7)
    ci = compile_instance(parse_instance(_grid_doc(rng, 12, 15, num_tasks=5, num_agvs=2), "grid"))
    g = ci.map_graph
    assert g.plain and not g.bit_rows
    for s in range(0, g.num_nodes, 7):
        if not g.free[s]:
            continue
        order, pred = g.search(s)
        for t in order[:: max(1, len(order) // 9)].tolist():
            chain = [t]
            while chain[-1] != s:
                chain.append(int(pred[chain[-1]]))
            assert g.plain_path(s, t) == chain[::-1]
