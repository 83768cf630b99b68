"""Write the large legal instances of issue 9 (seeded, deterministic) into a folder.

    python benchmarks/large-inputs/make.py [OUT_DIR]     (default benchmarks/large-inputs/files)

The files are not committed (several MB each); this script rewrites them byte for byte.

- ``euclid-10k.json``: euclidean map of 20,000 nodes, 10,000 tasks, 50 AGVs (about 1.9 MB).
- ``grid-1m-50k.json``: 1000 x 1000 open grid (5 % blocked cells, none touching), 50,000 tasks whose pickup and
  delivery are random free cells (about 95,000 distinct key nodes), 100 AGVs.
- ``graph-100k-100.json``: random geometric graph of 100,000 nodes (mean degree about 5, made
  connected), 100 tasks, 10 AGVs.
- ``graph-3-50k.json``: a 3-node graph, 50,000 tasks, 10 AGVs.
- ``grid-200k-2k.json``: generated 400 x 500 warehouse (``hybrid-sched generate --rows 400 --cols 500
  --tasks 2000 --agvs 100 --seed 9``), 2,000 tasks, 100 AGVs.
- ``over-tasks.json``, ``over-cells.json``: one step beyond the task and cell caps (for the exit-2 check).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

FORMAT = "hybrid-sched/instance@1"


def _doc(name: str, mp: dict, starts: list[str], ends: list[tuple[str, str]], rng: np.random.Generator) -> dict:
    n = len(ends)
    release = np.sort(np.round(rng.uniform(0, 600, n), 1))
    return {
        "format": FORMAT, "name": name, "map": mp,
        "agvs": [{"id": f"agv{i}", "start": s} for i, s in enumerate(starts)],
        "tasks": [{"id": f"t{j}", "pickup": p, "delivery": d, "release": float(release[j]),
                   "pickup_service": 1.0, "delivery_service": 1.0} for j, (p, d) in enumerate(ends)],
    }


def _distinct_pairs(count: int, n: int, rng: np.random.Generator) -> np.ndarray:
    a = rng.integers(n, size=count)
    b = (a + 1 + rng.integers(n - 1, size=count)) % n  # b != a
    return np.stack([a, b], axis=1)


def euclid_10k(rng: np.random.Generator) -> dict:
    pts = np.unique(np.round(rng.uniform(0, 1000, (21_000, 2)), 1), axis=0)[:20_000]
    pts = pts[rng.permutation(len(pts))]
    nodes = [{"id": f"n{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]
    ids = [v["id"] for v in nodes]
    pairs = _distinct_pairs(10_000, len(ids), rng)
    starts = [ids[i] for i in rng.integers(len(ids), size=50)]
    return _doc("euclid-10k", {"metric": "euclidean", "nodes": nodes}, starts,
                [(ids[a], ids[b]) for a, b in pairs], rng)


def open_grid(rows: int, cols: int, blocked: float, rng: np.random.Generator) -> np.ndarray:
    """Free-cell mask with isolated blocked cells, every free cell reachable from every other."""
    free = np.ones((rows, cols), dtype=bool)
    cand = rng.random((rows, cols)) < blocked
    cand[1::2, :] = False  # only cells of even row and even column may be blocked: every free cell
    cand[:, 1::2] = False  # touches an odd-row or odd-column line, and those lines are all free
    free[cand] = False
    return free


def grid_1m_50k(rng: np.random.Generator) -> dict:
    free = open_grid(1000, 1000, 0.2, rng)
    rows = ["".join("." if f else "@" for f in row) for row in free]
    cells = np.flatnonzero(free.ravel())

    def ids(k: int) -> str:
        return f"r{k // 1000}c{k % 1000}"

    pairs = _distinct_pairs(50_000, len(cells), rng)
    starts = [ids(int(cells[i])) for i in rng.integers(len(cells), size=100)]
    return _doc("grid-1m-50k", {"grid": rows}, starts,
                [(ids(int(cells[a])), ids(int(cells[b]))) for a, b in pairs], rng)


def graph_100k(rng: np.random.Generator) -> dict:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = 100_000
    pts = np.round(rng.uniform(0, 10_000, (n, 2)), 1)
    pts = np.unique(pts, axis=0)
    while len(pts) < n:
        pts = np.unique(np.vstack([pts, np.round(rng.uniform(0, 10_000, (n - len(pts), 2)), 1)]), axis=0)
    pts = pts[rng.permutation(n)]
    tree = cKDTree(pts)
    radius = 10_000 * np.sqrt(5.0 / (np.pi * n))
    pairs = tree.query_pairs(radius, output_type="ndarray")
    # join every other component to its nearest node outside it until one remains
    while True:
        g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        k, label = connected_components(g, directed=False)
        if k == 1:
            break
        main = np.bincount(label).argmax()
        main_idx = np.flatnonzero(label == main)
        main_tree = cKDTree(pts[main_idx])
        extra = []
        for c in np.unique(label[label != main]):
            members = np.flatnonzero(label == c)
            d, j = main_tree.query(pts[members])
            i = int(np.argmin(d))
            extra.append((int(members[i]), int(main_idx[j[i]])))
        pairs = np.vstack([pairs, np.array(extra)])
    length = np.round(np.hypot(*(pts[pairs[:, 0]] - pts[pairs[:, 1]]).T) * 1.1, 3)
    nodes = [{"id": f"n{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]
    edges = [{"from": f"n{a}", "to": f"n{b}", "length": float(max(w, 0.001))}
             for (a, b), w in zip(pairs.tolist(), length.tolist())]
    ends = _distinct_pairs(100, n, rng)
    starts = [f"n{i}" for i in rng.integers(n, size=10)]
    return _doc("graph-100k-100", {"nodes": nodes, "edges": edges}, starts,
                [(f"n{a}", f"n{b}") for a, b in ends], rng)


def graph_3_50k(rng: np.random.Generator) -> dict:
    nodes = [{"id": "A", "x": 0.0, "y": 0.0}, {"id": "B", "x": 10.0, "y": 0.0}, {"id": "C", "x": 5.0, "y": 8.0}]
    edges = [{"from": "A", "to": "B"}, {"from": "B", "to": "C"}, {"from": "C", "to": "A", "length": 12.5}]
    ids = ["A", "B", "C"]
    ends = _distinct_pairs(50_000, 3, rng)
    return _doc("graph-3-50k", {"nodes": nodes, "edges": edges}, [ids[i % 3] for i in range(10)],
                [(ids[a], ids[b]) for a, b in ends], rng)


def grid_200k_2k() -> dict:
    from hybrid_sched.generate import GeneratorConfig, generate_instance

    return generate_instance(GeneratorConfig(map="warehouse", rows=400, cols=500, num_tasks=2000, num_agvs=100,
                                             seed=9))


def over_tasks(rng: np.random.Generator) -> dict:
    from hybrid_sched.schema import MAX_TASKS

    doc = graph_3_50k(rng)
    ends = _distinct_pairs(MAX_TASKS + 1, 3, rng)
    ids = ["A", "B", "C"]
    doc["name"] = "over-tasks"
    doc["tasks"] = [{"id": f"t{j}", "pickup": ids[a], "delivery": ids[b]} for j, (a, b) in enumerate(ends)]
    return doc


def over_cells() -> dict:
    from hybrid_sched.instance import MAX_GRID_CELLS

    side = int(np.ceil(np.sqrt(MAX_GRID_CELLS + 1)))
    return {"format": FORMAT, "name": "over-cells", "map": {"grid": ["." * side] * side},
            "agvs": [{"id": "a", "start": "r0c0"}], "tasks": [{"id": "t", "pickup": "r0c1", "delivery": "r1c0"}]}


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent / "files"
    out.mkdir(parents=True, exist_ok=True)
    makers = {
        "euclid-10k": lambda: euclid_10k(np.random.default_rng(1)),
        "grid-1m-50k": lambda: grid_1m_50k(np.random.default_rng(2)),
        "graph-100k-100": lambda: graph_100k(np.random.default_rng(3)),
        "graph-3-50k": lambda: graph_3_50k(np.random.default_rng(4)),
        "grid-200k-2k": grid_200k_2k,
        "over-tasks": lambda: over_tasks(np.random.default_rng(5)),
        "over-cells": over_cells,
    }
    only = set(argv[2:])
    for name, make in makers.items():
        if only and name not in only:
            continue
        path = out / f"{name}.json"
        path.write_text(json.dumps(make(), separators=(",", ":")) + "\n", encoding="utf-8")
        print(f"{path}: {path.stat().st_size:,} bytes", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
