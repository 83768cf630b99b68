"""Seeded instance generators: warehouse grids, graph maps, euclidean maps.

Every generator returns an instance *dict* in the format of spec section 2
(``hybrid-sched/instance@1``), and every dict it returns has been parsed with
:func:`hybrid_sched.instance.parse_instance` and compiled with
:func:`hybrid_sched.compiled.compile_instance` (see :func:`check_instance`),
so a generated instance is always a valid one.

All randomness comes from ``numpy.random.default_rng(seed)``; the map, the
fleet, the task stream and the due times draw from four independent child
streams (``Generator.spawn``), so that the same seed gives the same map
whatever the number of tasks or AGVs.

Maps
----
``warehouse``
    A grid with a free border ring (the stations and depots sit on it), bands
    of ``shelf_depth`` rack rows separated by one-row aisles, and racks cut
    into blocks of ``block_len`` cells by one-column cross aisles. Blocks are
    filled in a random order until the shelf density is closest to
    ``shelf_density``; every free cell stays reachable from every other one.
    Pickup and drop stations are distinct cells of the border (corners
    excluded), AGV depots border cells left over. With
    ``storage_fraction`` > 0, that share of the tasks is storage work: an
    inbound task from a pickup station to a rack face (a free cell next to a
    shelf), or an outbound task from a rack face to a drop station.
``graph``
    A random geometric graph on ``num_nodes`` points of a square of side
    ``extent`` (pairs closer than ``radius``), united with the Euclidean
    minimum spanning tree so that it is connected. Tree edges are two-way;
    a share ``one_way`` of the other edges becomes one-way, which keeps the
    graph strongly connected. Edge lengths are the straight-line distance
    times ``U(detour)``.
``euclidean``
    ``num_nodes`` points of the square, every pair joined by its straight
    line.

On graph and euclidean maps every node is a station: a task's pickup and
delivery are two distinct nodes drawn uniformly, and depots are drawn from the
nodes too.

Task stream
-----------
Releases are uniform over ``[0, release_horizon]`` (task ids in release
order); services and weights are uniform over their ranges; the due time is
``release + U(tightness) * s`` where ``s`` is the task's own minimum service
time, ``pickup_service + delivery_service + loaded distance / v`` with ``v``
the fastest AGV's speed. Times are rounded to 0.1 (due times upwards).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_sched.errors import InputError
from hybrid_sched.model import Constraints, Objective, field_default
from hybrid_sched.schema import INSTANCE_FORMAT

log = logging.getLogger(__name__)

MAP_KINDS = ("warehouse", "graph", "euclidean")
MODES = ("hard", "soft", "off")
TIME_UNITS = ("s", "min", "h")
PRESETS = ("paper",)


@dataclass(frozen=True)
class GeneratorConfig:
    """Every knob of the generator (the CLI option of each is in :data:`OPTION_NAMES`)."""

    map: str = "warehouse"
    """Map form: ``warehouse`` (grid), ``graph`` or ``euclidean``."""
    num_tasks: int = 10
    """Number of tasks."""
    num_agvs: int = 3
    """Number of AGVs."""
    seed: int = 0
    """Seed of ``numpy.random.default_rng``."""
    name: str | None = None
    """Instance name; default built from the map, the sizes and the seed."""
    time_unit: str = "s"
    """Unit of every time in the file: ``s``, ``min`` or ``h`` (it changes only ``throughput_per_hour``)."""

    rows: int = 20
    """Warehouse: grid rows (including the free border ring)."""
    cols: int = 20
    """Warehouse: grid columns (including the free border ring)."""
    shelf_density: float = 0.25
    """Warehouse: target share of all cells that are shelves."""
    shelf_depth: int = 2
    """Warehouse: rack rows per band (bands are separated by one aisle row)."""
    block_len: int = 4
    """Warehouse: cells per rack block between two cross aisles."""
    num_stations: int | None = None
    """Warehouse: pickup stations (and as many drop stations); default ``max(2, (rows + cols) // 8)``."""
    num_depots: int | None = None
    """AGV depots (AGVs are spread over them in turn); default ``ceil(num_agvs / 3)``."""
    storage_fraction: float = 0.0
    """Warehouse: share of tasks with one end at a rack face instead of a station."""

    num_nodes: int = 30
    """Graph / euclidean: number of nodes."""
    extent: float = 100.0
    """Graph / euclidean: side of the square the nodes lie in."""
    radius: float | None = None
    """Graph: connection radius; default ``extent * sqrt(5 / (pi * num_nodes))`` (mean degree about 5)."""
    one_way: float = 0.0
    """Graph: share of the non-tree edges that are one-way."""
    detour: tuple[float, float] = (1.0, 1.0)
    """Graph: edge length = straight-line distance x U(detour)."""

    release_horizon: float = 60.0
    """Releases are uniform over ``[0, release_horizon]``."""
    service: tuple[float, float] = (1.0, 3.0)
    """Pickup and delivery service times, each U(service)."""
    weight: tuple[float, float] = (1.0, 1.0)
    """Task weights, U(weight)."""
    tightness: tuple[float, float] | None = (1.2, 2.0)
    """Due = release + U(tightness) x own minimum service time; None: no due times."""

    speed: tuple[float, float] = (1.0, 1.0)
    """AGV speeds, U(speed) (equal bounds: one speed for all)."""
    available_at: tuple[float, float] = (0.0, 0.0)
    """AGV availability times, U(available_at)."""
    max_distance: float | None = None
    """Range of every AGV (None: unlimited)."""

    w_makespan: float = field_default(Objective, "makespan")
    """Objective weight of the makespan."""
    w_mean_completion: float = field_default(Objective, "mean_completion")
    """Objective weight of the mean task completion time."""
    w_distance: float = field_default(Objective, "distance")
    """Objective weight of the total distance."""
    alpha: float = field_default(Objective, "alpha")
    """Tardiness price factor alpha."""
    k: float = field_default(Objective, "k")
    """Tardiness price exponent k (>= 1)."""

    zeta: float = field_default(Constraints, "zeta")
    """Balance factor: T_max <= zeta * T_avg."""
    balance: str = field_default(Constraints, "balance")
    """Balance mode: hard, soft or off."""
    deadlines: str = field_default(Constraints, "deadlines")
    """Deadline mode: hard, soft or off."""
    return_to_start: bool = field_default(Constraints, "return_to_start")
    """Whether each AGV's finishing time includes the way back to its start."""
    mu: float = field_default(Constraints, "mu")
    """Penalty factor mu."""
    a: float = field_default(Constraints, "a")
    """Penalty exponent of inequalities."""
    b: float = field_default(Constraints, "b")
    """Penalty exponent of equalities."""


OPTION_NAMES = {
    "map": "--map", "num_tasks": "--tasks", "num_agvs": "--agvs", "seed": "--seed", "name": "--name",
    "time_unit": "--time-unit", "rows": "--rows", "cols": "--cols", "shelf_density": "--shelf-density",
    "shelf_depth": "--shelf-depth",
    "block_len": "--block-len", "num_stations": "--stations", "num_depots": "--depots",
    "storage_fraction": "--storage-fraction", "num_nodes": "--nodes", "extent": "--extent",
    "radius": "--radius", "one_way": "--one-way", "detour": "--detour", "release_horizon": "--release-horizon",
    "service": "--service", "weight": "--weight", "tightness": "--tightness", "speed": "--speed",
    "available_at": "--available-at", "max_distance": "--max-distance", "w_makespan": "--w-makespan",
    "w_mean_completion": "--w-mean-completion", "w_distance": "--w-distance", "alpha": "--alpha", "k": "--k",
    "zeta": "--zeta", "balance": "--balance", "deadlines": "--deadlines", "return_to_start": "--return-to-start",
    "mu": "--mu", "a": "--penalty-a", "b": "--penalty-b",
}
"""CLI option of every :class:`GeneratorConfig` field, for error messages."""

GRAPH_MAX_NODES = 5_000
"""Most nodes ``--map graph`` generates: its spanning tree reads a dense n x n matrix (600 MB at 5,000)."""

_RANGE_FIELDS = ("detour", "service", "weight", "tightness", "speed", "available_at")


def paper_config(num_tasks: int = 15, seed: int = 0) -> GeneratorConfig:
    """The paper's scenario (spec ``ippo.md`` section 4).

    A 20 x 20 warehouse grid with shelf blocks on about 25 % of the cells,
    pickup and drop stations on the border, 5 AGVs of speed 1, releases over
    the first 60 s, due = release + U(1.2, 2.0) x the task's own service time,
    zeta 1.2, alpha 1, k 2, penalty exponents a = b = 2 (mu 100, soft balance
    and deadlines, objective ``T_max + J + mu * P``).
    """
    return GeneratorConfig(
        map="warehouse", num_tasks=num_tasks, num_agvs=5, seed=seed, name=f"paper-t{num_tasks}-s{seed}",
        rows=20, cols=20, shelf_density=0.25, shelf_depth=2, block_len=4, storage_fraction=0.0,
        release_horizon=60.0, service=(1.0, 3.0), weight=(1.0, 1.0), tightness=(1.2, 2.0),
        speed=(1.0, 1.0), available_at=(0.0, 0.0), max_distance=None,
        w_makespan=1.0, w_mean_completion=0.0, w_distance=0.0, alpha=1.0, k=2.0,
        zeta=1.2, balance="soft", deadlines="soft", return_to_start=False, mu=100.0, a=2.0, b=2.0,
    )


# --- validation of the knobs ---------------------------------------------------

def _bad(name: str, message: str) -> InputError:
    return InputError(f"{OPTION_NAMES.get(name, name)}: {message}")


def _check_range(cfg: GeneratorConfig, name: str, low: float, strict: bool = False) -> None:
    value = getattr(cfg, name)
    if value is None:
        return
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _bad(name, f"bounds must be finite numbers (got {lo:g},{hi:g})")
    if (lo <= low) if strict else (lo < low):
        raise _bad(name, f"lower bound must be {'>' if strict else '>='} {low:g} (got {lo:g})")
    if hi < lo:
        raise _bad(name, f"upper bound must be >= lower bound (got {lo:g},{hi:g})")


def validate_config(cfg: GeneratorConfig) -> None:
    """Check every knob, raising :class:`InputError` that names the CLI option.

    Raises
    ------
    InputError
        For example ``--tasks: must be >= 1 (got 0)``.
    """
    def num(name: str, low: float, high: float | None = None, strict: bool = False, optional: bool = False):
        value = getattr(cfg, name)
        if value is None:
            if optional:
                return
            raise _bad(name, "is required")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _bad(name, f"must be a finite number (got {value!r})")
        if (value <= low) if strict else (value < low):
            raise _bad(name, f"must be {'>' if strict else '>='} {low:g} (got {value:g})")
        if high is not None and value > high:
            raise _bad(name, f"must be <= {high:g} (got {value:g})")

    if cfg.map not in MAP_KINDS:
        raise _bad("map", f"must be one of {', '.join(MAP_KINDS)} (got {cfg.map!r})")
    if cfg.time_unit not in TIME_UNITS:
        raise _bad("time_unit", f"must be one of {', '.join(TIME_UNITS)} (got {cfg.time_unit!r})")
    for name in ("balance", "deadlines"):
        if getattr(cfg, name) not in MODES:
            raise _bad(name, f"must be one of {', '.join(MODES)} (got {getattr(cfg, name)!r})")
    from hybrid_sched import schema

    num("num_tasks", 1, schema.MAX_TASKS)  # the instance caps (docs/limits.md): a generated file is a legal one
    num("num_agvs", 1, schema.MAX_AGVS)
    num("seed", 0)
    if cfg.name is not None and not (1 <= len(cfg.name) <= 200):
        raise _bad("name", "must have 1 to 200 characters")
    if cfg.map == "warehouse":
        num("rows", 4)
        num("cols", 4)
        num("shelf_density", 0.0, 0.9)
        num("shelf_depth", 1)
        num("block_len", 1)
        num("num_stations", 1, optional=True)
        num("storage_fraction", 0.0, 1.0)
        if isinstance(cfg.rows, int) and isinstance(cfg.cols, int) and cfg.rows * cfg.cols > schema.MAX_GRID_CELLS:
            raise _bad("rows", f"rows x cols = {cfg.rows * cfg.cols:,} is above the cap of "
                       f"{schema.MAX_GRID_CELLS:,} grid cells (docs/limits.md)")
    else:
        # graph maps: the spanning tree is taken over the dense n x n distance matrix (3 x 8 n^2 bytes)
        num("num_nodes", 2, GRAPH_MAX_NODES if cfg.map == "graph" else schema.MAX_NODES)
        num("extent", 0.0, strict=True)
        num("radius", 0.0, strict=True, optional=True)
        num("one_way", 0.0, 1.0)
        _check_range(cfg, "detour", 0.0, strict=True)
    num("num_depots", 1, optional=True)
    num("release_horizon", 0.0)
    _check_range(cfg, "service", 0.0)
    _check_range(cfg, "weight", 0.0, strict=True)
    _check_range(cfg, "tightness", 0.0)
    _check_range(cfg, "speed", 0.0, strict=True)
    _check_range(cfg, "available_at", 0.0)
    num("max_distance", 0.0, strict=True, optional=True)
    for name in ("w_makespan", "w_mean_completion", "w_distance", "alpha", "mu"):
        num(name, 0.0)
    for name in ("k", "zeta", "a", "b"):
        num(name, 1.0)


# --- maps --------------------------------------------------------------------

def _uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int, digits: int = 1) -> np.ndarray:
    lo, hi = bounds
    if lo == hi:
        return np.full(size, float(lo))
    return np.clip(np.round(rng.uniform(lo, hi, size), digits), lo, hi)  # rounding stays within the bounds


def rack_blocks(rows: int, cols: int, shelf_depth: int = 2, block_len: int = 4) -> list[tuple[int, int, int, int]]:
    """Every rack block ``(r0, r1, c0, c1)`` (half-open) of the warehouse layout.

    Bands of ``shelf_depth`` rows start at row 1 and are separated by one aisle
    row; the border ring stays free. Along each band, blocks of ``block_len``
    cells are separated by one cross-aisle column (the last may be shorter).
    """
    blocks = []
    r = 1
    while r + shelf_depth <= rows - 1:
        c = 1
        while c < cols - 1:
            blocks.append((r, r + shelf_depth, c, min(c + block_len, cols - 1)))
            c += block_len + 1
        r += shelf_depth + 1
    return blocks


def warehouse_grid(rows: int, cols: int, rng: np.random.Generator, shelf_density: float = 0.25,
                   shelf_depth: int = 2, block_len: int = 4) -> np.ndarray:
    """A warehouse layout as a boolean array, ``True`` where a cell is a shelf.

    Rack blocks (:func:`rack_blocks`) are taken in a random order and kept
    when they bring the shelf count closer to ``shelf_density * rows * cols``.
    Each block spans its whole band, so a free cell in a band lies in a free
    column of that band that meets the aisle rows; all free cells are
    connected.

    Raises
    ------
    InputError
        When the layout cannot hold that many shelves (``--shelf-density``).
    """
    blocks = rack_blocks(rows, cols, shelf_depth, block_len)
    sizes = [(r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in blocks]
    target = shelf_density * rows * cols
    if sum(sizes) < target - 0.5 * max(sizes, default=0) - 0.5:
        raise _bad("shelf_density", f"a {rows} x {cols} layout with --shelf-depth {shelf_depth} and --block-len "
                   f"{block_len} holds at most {sum(sizes) / (rows * cols):.2f} shelves (got {shelf_density:g})")
    shelf = np.zeros((rows, cols), dtype=bool)
    total = 0
    for i in rng.permutation(len(blocks)):
        if abs(total + sizes[i] - target) < abs(total - target):
            r0, r1, c0, c1 = blocks[i]
            shelf[r0:r1, c0:c1] = True
            total += sizes[i]
    return shelf


def _cell(r: int, c: int) -> str:
    return f"r{r}c{c}"


def _warehouse_map(cfg: GeneratorConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Grid rows plus the node lists tasks and depots draw from."""
    rows, cols = cfg.rows, cfg.cols
    shelf = warehouse_grid(rows, cols, rng, cfg.shelf_density, cfg.shelf_depth, cfg.block_len)
    border = [(0, c) for c in range(cols)] + [(r, cols - 1) for r in range(1, rows)] + \
        [(rows - 1, c) for c in range(cols - 2, -1, -1)] + [(r, 0) for r in range(rows - 2, 0, -1)]
    corners = {(0, 0), (0, cols - 1), (rows - 1, 0), (rows - 1, cols - 1)}
    sides = [p for p in border if p not in corners]
    num_stations = cfg.num_stations if cfg.num_stations is not None else max(2, (rows + cols) // 8)
    if 2 * num_stations > len(sides):
        raise _bad("num_stations", f"a {rows} x {cols} grid has room for at most {len(sides) // 2} "
                   f"(got {num_stations})")
    chosen = rng.choice(len(sides), 2 * num_stations, replace=False)
    pickups = [sides[i] for i in sorted(chosen[:num_stations])]
    drops = [sides[i] for i in sorted(chosen[num_stations:])]
    used = set(pickups) | set(drops)
    spare = [p for p in border if p not in used]
    num_depots = cfg.num_depots if cfg.num_depots is not None else math.ceil(cfg.num_agvs / 3)
    if num_depots > len(spare):
        raise _bad("num_depots", f"only {len(spare)} border cells are left for depots (got {num_depots})")
    depots = [spare[i] for i in sorted(rng.choice(len(spare), num_depots, replace=False))]
    free = ~shelf
    near_shelf = np.zeros_like(shelf)
    near_shelf[1:, :] |= shelf[:-1, :]
    near_shelf[:-1, :] |= shelf[1:, :]
    near_shelf[:, 1:] |= shelf[:, :-1]
    near_shelf[:, :-1] |= shelf[:, 1:]
    faces = [(int(r), int(c)) for r, c in np.argwhere(free & near_shelf)]
    return {
        "map": {"grid": ["".join("@" if s else "." for s in row) for row in shelf]},
        "pickups": [_cell(*p) for p in pickups],
        "drops": [_cell(*p) for p in drops],
        "faces": [_cell(*p) for p in faces],
        "depots": [_cell(*p) for p in depots],
    }


def _points(num_nodes: int, extent: float, rng: np.random.Generator) -> np.ndarray:
    """Distinct points of the square, rounded to 0.1."""
    if num_nodes > (round(extent * 10) + 1) ** 2:
        raise _bad("num_nodes", f"{num_nodes} distinct points do not fit a square of side {extent:g} at 0.1")
    pts = np.round(rng.uniform(0.0, extent, (num_nodes, 2)), 1)
    while True:
        _, first = np.unique(pts, axis=0, return_index=True)
        dup = np.setdiff1d(np.arange(num_nodes), first)
        if not len(dup):
            return pts
        pts[dup] = np.round(rng.uniform(0.0, extent, (len(dup), 2)), 1)


def _graph_map(cfg: GeneratorConfig, rng: np.random.Generator) -> dict[str, Any]:
    from scipy.sparse.csgraph import minimum_spanning_tree

    n = cfg.num_nodes
    pts = _points(n, cfg.extent, rng)
    ids = [f"n{i}" for i in range(n)]
    nodes = [{"id": ids[i], "x": float(pts[i, 0]), "y": float(pts[i, 1])} for i in range(n)]
    if cfg.map == "euclidean":
        mp: dict[str, Any] = {"metric": "euclidean", "nodes": nodes}
    else:
        diff = pts[:, None, :] - pts[None, :, :]
        d = np.sqrt((diff ** 2).sum(axis=2))
        tree = minimum_spanning_tree(d).toarray() > 0
        tree = tree | tree.T
        radius = cfg.radius if cfg.radius is not None else cfg.extent * math.sqrt(5.0 / (math.pi * n))
        iu, ju = np.triu_indices(n, 1)
        keep = tree[iu, ju] | (d[iu, ju] <= radius)
        iu, ju = iu[keep], ju[keep]
        in_tree = tree[iu, ju]
        factor = _uniform(rng, cfg.detour, len(iu), digits=3)
        one_way = ~in_tree & (rng.random(len(iu)) < cfg.one_way)
        flip = rng.random(len(iu)) < 0.5
        edges = []
        for e in range(len(iu)):
            u, v = (ju[e], iu[e]) if one_way[e] and flip[e] else (iu[e], ju[e])
            edges.append({"from": ids[u], "to": ids[v], "length": round(float(d[u, v] * factor[e]), 3),
                          "bidirectional": not bool(one_way[e])})
        mp = {"nodes": nodes, "edges": edges}
    num_depots = cfg.num_depots if cfg.num_depots is not None else math.ceil(cfg.num_agvs / 3)
    if num_depots > n:
        raise _bad("num_depots", f"the map has only {n} nodes (got {num_depots})")
    depots = [ids[i] for i in sorted(rng.choice(n, num_depots, replace=False))]
    return {"map": mp, "nodes": ids, "depots": depots}


# --- fleet and tasks -----------------------------------------------------------

def _agvs(cfg: GeneratorConfig, depots: list[str], rng: np.random.Generator) -> list[dict[str, Any]]:
    speed = _uniform(rng, cfg.speed, cfg.num_agvs)
    avail = _uniform(rng, cfg.available_at, cfg.num_agvs)
    return [
        {"id": f"agv{i}", "start": depots[i % len(depots)], "speed": float(speed[i]),
         "available_at": float(avail[i]), "max_distance": cfg.max_distance}
        for i in range(cfg.num_agvs)
    ]


def _task_ends(cfg: GeneratorConfig, site: dict[str, Any], rng: np.random.Generator) -> list[tuple[str, str]]:
    n = cfg.num_tasks
    if cfg.map != "warehouse":
        nodes = site["nodes"]
        ends = []
        for _ in range(n):
            i, j = rng.choice(len(nodes), 2, replace=False)
            ends.append((nodes[i], nodes[j]))
        return ends
    pickups, drops, faces = site["pickups"], site["drops"], site["faces"]
    storage = rng.random(n) < cfg.storage_fraction if faces else np.zeros(n, dtype=bool)
    inbound = rng.random(n) < 0.5
    p = rng.integers(len(pickups), size=n)
    q = rng.integers(len(drops), size=n)
    f = rng.integers(max(len(faces), 1), size=n)
    ends = []
    for t in range(n):
        if not storage[t]:
            ends.append((pickups[p[t]], drops[q[t]]))
        elif inbound[t]:
            ends.append((pickups[p[t]], faces[f[t]]))
        else:
            ends.append((faces[f[t]], drops[q[t]]))
    return ends


def _tasks(cfg: GeneratorConfig, ends: list[tuple[str, str]], rng: np.random.Generator) -> list[dict[str, Any]]:
    n = cfg.num_tasks
    release = np.sort(_uniform(rng, (0.0, cfg.release_horizon), n))
    ps = _uniform(rng, cfg.service, n)
    ds = _uniform(rng, cfg.service, n)
    weight = _uniform(rng, cfg.weight, n)
    return [
        {"id": f"t{t}", "pickup": ends[t][0], "delivery": ends[t][1], "release": float(release[t]), "due": None,
         "pickup_service": float(ps[t]), "delivery_service": float(ds[t]), "weight": float(weight[t])}
        for t in range(n)
    ]


def _number(x: float) -> float | int:
    """Integral exponents as JSON integers (``"k": 2``), like the spec's examples."""
    return int(x) if float(x).is_integer() else float(x)


def default_name(cfg: GeneratorConfig) -> str:
    """``wh20x20-t10-a3-s0``, ``graph30-t10-a3-s0`` or ``euclid30-t10-a3-s0``."""
    if cfg.map == "warehouse":
        where = f"wh{cfg.rows}x{cfg.cols}"
    else:
        where = f"{'graph' if cfg.map == 'graph' else 'euclid'}{cfg.num_nodes}"
    return f"{where}-t{cfg.num_tasks}-a{cfg.num_agvs}-s{cfg.seed}"


def check_instance(doc: dict[str, Any], source: str | None = None):
    """Parse and compile an instance dict: the full check of spec section 2.

    Returns
    -------
    CompiledInstance

    Raises
    ------
    InvalidInstanceError
        When the dict breaks a rule of the format.
    """
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.instance import parse_instance

    src = source or str(doc.get("name", "generated instance"))
    return compile_instance(parse_instance(doc, src), source=src)


def generate_instance(cfg: GeneratorConfig) -> dict[str, Any]:
    """Generate one instance dict from ``cfg`` (validated, parsed and compiled).

    Parameters
    ----------
    cfg
        The knobs; see :class:`GeneratorConfig`.

    Returns
    -------
    dict
        A ``hybrid-sched/instance@1`` document, every field explicit.

    Raises
    ------
    InputError
        When a knob is out of range, naming its CLI option.
    """
    validate_config(cfg)
    map_rng, fleet_rng, task_rng, due_rng = np.random.default_rng(cfg.seed).spawn(4)
    site = _warehouse_map(cfg, map_rng) if cfg.map == "warehouse" else _graph_map(cfg, map_rng)
    agvs = _agvs(cfg, site["depots"], fleet_rng)
    tasks = _tasks(cfg, _task_ends(cfg, site, task_rng), task_rng)
    doc = {
        "format": INSTANCE_FORMAT,
        "name": cfg.name or default_name(cfg),
        "time_unit": cfg.time_unit,
        "map": site["map"],
        "agvs": agvs,
        "tasks": tasks,
        "objective": {
            "makespan": float(cfg.w_makespan), "mean_completion": float(cfg.w_mean_completion),
            "distance": float(cfg.w_distance), "tardiness": {"alpha": float(cfg.alpha), "k": _number(cfg.k)},
        },
        "constraints": {
            "zeta": float(cfg.zeta), "balance": cfg.balance, "deadlines": cfg.deadlines,
            "return_to_start": bool(cfg.return_to_start),
            "penalty": {"mu": float(cfg.mu), "a": _number(cfg.a), "b": _number(cfg.b)},
        },
    }
    ci = check_instance(doc)
    if cfg.tightness is not None:
        # The task's own minimum service time: services plus the loaded leg at the fastest speed.
        own = ci.pickup_service + ci.delivery_service + ci.loaded_dist / float(ci.speed.max())
        slack = due_rng.uniform(cfg.tightness[0], cfg.tightness[1], cfg.num_tasks)
        due = np.ceil(np.round((ci.release + slack * own) * 10.0, 6)) / 10.0
        for t, task in enumerate(doc["tasks"]):
            task["due"] = float(due[t])
        check_instance(doc)
    log.info("generated %s: %d tasks, %d AGVs, %d key nodes", doc["name"], cfg.num_tasks, cfg.num_agvs,
             len(ci.key_nodes))
    return doc


# --- the compile benchmark ---------------------------------------------------

def bench_compile(rows: int = 100, cols: int = 100, num_tasks: int = 200, num_agvs: int = 20,
                  storage_fraction: float = 0.5, repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """Time :func:`~hybrid_sched.compiled.compile_instance` on a generated warehouse instance.

    Returns
    -------
    dict
        The sizes, the number of key nodes, and the best and median of
        ``repeats`` compile times in seconds (parsing excluded).
    """
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.instance import parse_instance

    cfg = GeneratorConfig(map="warehouse", rows=rows, cols=cols, num_tasks=num_tasks, num_agvs=num_agvs,
                          storage_fraction=storage_fraction, seed=seed)
    doc = generate_instance(cfg)
    inst = parse_instance(doc, "bench")
    times, key_nodes = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        ci = compile_instance(inst)
        times.append(time.perf_counter() - t0)
        key_nodes = len(ci.key_nodes)
    t0 = time.perf_counter()
    parse_instance(doc, "bench")
    parse_s = time.perf_counter() - t0
    return {"rows": rows, "cols": cols, "cells": rows * cols, "free_cells": len(inst.map.nodes),
            "num_tasks": num_tasks, "num_agvs": num_agvs, "key_nodes": key_nodes, "repeats": repeats,
            "compile_best_s": round(min(times), 4), "compile_median_s": round(float(np.median(times)), 4),
            "parse_s": round(parse_s, 4)}


# --- command line --------------------------------------------------------------

def add_generate_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hybrid-sched generate`` to ``parser``.

    Every option defaults to None so that the chosen preset (or
    :class:`GeneratorConfig`'s default) fills it; ranges are ``LO,HI`` or a
    single number.
    """
    g = parser.add_argument_group("what to generate")
    g.add_argument("--preset", choices=PRESETS, help="start from a named scenario (paper: ippo.md section 4); "
                   "other options override it")
    g.add_argument("--map", choices=MAP_KINDS, help="map form (default warehouse)")
    g.add_argument("--tasks", type=int, metavar="N", dest="num_tasks", help="number of tasks (default 10)")
    g.add_argument("--agvs", type=int, metavar="N", dest="num_agvs", help="number of AGVs (default 3; paper 5)")
    g.add_argument("--seed", type=int, metavar="N",
                   help="random seed (default 0); with --count, the first of the seeds")
    g.add_argument("--name", help="instance name (default e.g. wh20x20-t10-a3-s0); with --count, a prefix")
    g.add_argument("--time-unit", choices=TIME_UNITS, help="unit of the times in the file (default s)")
    w = parser.add_argument_group("warehouse map")
    w.add_argument("--rows", type=int, metavar="N", help="grid rows with the border ring (default 20)")
    w.add_argument("--cols", type=int, metavar="N", help="grid columns with the border ring (default 20)")
    w.add_argument("--shelf-density", type=float, metavar="X", help="share of cells that are shelves (default 0.25)")
    w.add_argument("--shelf-depth", type=int, metavar="N", help="rack rows per band (default 2)")
    w.add_argument("--block-len", type=int, metavar="N", help="cells per rack block between cross aisles (default 4)")
    w.add_argument("--stations", type=int, metavar="N", dest="num_stations",
                   help="pickup stations, and as many drop stations (default max(2, (rows+cols)//8))")
    w.add_argument("--storage-fraction", type=float, metavar="X",
                   help="share of tasks between a station and a rack face (default 0)")
    m = parser.add_argument_group("graph and euclidean maps")
    m.add_argument("--nodes", type=int, metavar="N", dest="num_nodes", help="number of nodes (default 30)")
    m.add_argument("--extent", type=float, metavar="X", help="side of the square of nodes (default 100)")
    m.add_argument("--radius", type=float, metavar="X", help="graph: connection radius (default: mean degree about 5)")
    m.add_argument("--one-way", type=float, metavar="X", help="graph: share of non-tree edges made one-way (default 0)")
    m.add_argument("--detour", metavar="LO,HI", help="graph: edge length = distance x U(LO,HI) (default 1)")
    f = parser.add_argument_group("fleet and tasks")
    f.add_argument("--depots", type=int, metavar="N", dest="num_depots", help="AGV depots (default ceil(agvs/3))")
    f.add_argument("--speed", metavar="LO,HI", help="AGV speed, or LO,HI for heterogeneous speeds (default 1)")
    f.add_argument("--available-at", metavar="LO,HI", help="AGV availability time, or LO,HI (default 0)")
    f.add_argument("--max-distance", type=float, metavar="X", help="range of every AGV (default unlimited)")
    f.add_argument("--release-horizon", type=float, metavar="X", help="releases uniform over [0, H] (default 60)")
    f.add_argument("--service", metavar="LO,HI", help="pickup and delivery service times U(LO,HI) (default 1,3)")
    f.add_argument("--weight", metavar="LO,HI", help="task weights U(LO,HI) (default 1)")
    f.add_argument("--tightness", metavar="LO,HI",
                   help="due = release + U(LO,HI) x own service time (default 1.2,2.0); "
                   "'none' for no due times")
    o = parser.add_argument_group("objective and constraints")
    o.add_argument("--w-makespan", type=float, metavar="X", help="weight of the makespan (default 1)")
    o.add_argument("--w-mean-completion", type=float, metavar="X", help="weight of the mean completion (default 0)")
    o.add_argument("--w-distance", type=float, metavar="X", help="weight of the total distance (default 0)")
    o.add_argument("--alpha", type=float, metavar="X", help="tardiness factor alpha (default 1)")
    o.add_argument("--k", type=float, metavar="X", help="tardiness exponent k >= 1 (default 1; paper 2)")
    o.add_argument("--zeta", type=float, metavar="X", help="balance factor zeta >= 1 (default 1.5; paper 1.2)")
    o.add_argument("--balance", choices=MODES, help="balance mode (default soft)")
    o.add_argument("--deadlines", choices=MODES, help="deadline mode (default soft)")
    o.add_argument("--return-to-start", action=argparse.BooleanOptionalAction, default=None,
                   help="AGVs finish back at their start (default no)")
    o.add_argument("--mu", type=float, metavar="X", help="penalty factor mu (default 100)")
    o.add_argument("--penalty-a", type=float, metavar="X", dest="a",
                   help="penalty exponent of inequalities (default 1)")
    o.add_argument("--penalty-b", type=float, metavar="X", dest="b", help="penalty exponent of equalities (default 1)")
    out = parser.add_argument_group("output")
    out.add_argument("--output", "-o", help="write the instance here instead of stdout")
    out.add_argument("--count", type=int, metavar="N", default=1,
                     help="generate N instances, seeds SEED..SEED+N-1 "
                     "(needs --out-dir when > 1)")
    out.add_argument("--out-dir", help="write each instance to OUT_DIR/NAME.json")


def _parse_range(option: str, text: str | None, allow_none: bool = False, cast=float):
    """``"X"`` or ``"LO,HI"`` as a pair of finite numbers (``cast`` each); ``"none"`` when allowed."""
    if text is None:
        return None
    if allow_none and text.strip().lower() == "none":
        return "none"
    parts = text.split(",")
    try:
        values = [cast(p) for p in parts]
    except ValueError:
        raise InputError(f"{option}: expected a number or LO,HI, got {text!r}") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2:
        raise InputError(f"{option}: expected a number or LO,HI, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{option}: bounds must be finite numbers, got {text!r}")
    return (values[0], values[1])


def config_from_args(args: argparse.Namespace, seed: int | None = None) -> GeneratorConfig:
    """The :class:`GeneratorConfig` of parsed ``generate`` options (preset first, then each given option)."""
    base = paper_config() if getattr(args, "preset", None) == "paper" else GeneratorConfig()
    changes: dict[str, Any] = {}
    for fld in dataclasses.fields(GeneratorConfig):
        if fld.name in ("name", "seed") or not hasattr(args, fld.name):
            continue
        value = getattr(args, fld.name)
        if value is None:
            continue
        if fld.name in _RANGE_FIELDS:
            value = _parse_range(OPTION_NAMES[fld.name], value, allow_none=fld.name == "tightness")
            if value == "none":
                value = None
        changes[fld.name] = value
    cfg = dataclasses.replace(base, **changes)
    seed = seed if seed is not None else (args.seed if args.seed is not None else 0)
    name = args.name
    if name is None and getattr(args, "preset", None) == "paper":
        name = f"paper-t{cfg.num_tasks}-s{seed}"
    elif name is not None and args.count != 1:
        name = f"{name}-s{seed}"
    return dataclasses.replace(cfg, seed=seed, name=name)


def generate_from_args(args: argparse.Namespace) -> int:
    """Run ``hybrid-sched generate``: write the instance(s), return the exit code (0).

    Raises
    ------
    InputError
        For a bad option, naming it (the CLI prints one line and exits 2).
    """
    from hybrid_sched.jsonio import write_json_atomic

    if args.count < 1:
        raise InputError(f"--count: must be >= 1 (got {args.count})")
    if args.count > 1 and not args.out_dir:
        raise InputError("--count: more than one instance needs --out-dir")
    if args.output and args.out_dir:
        raise InputError("--output: give either --output or --out-dir, not both")
    first = args.seed if args.seed is not None else 0
    if first < 0:
        raise InputError(f"--seed: must be >= 0 (got {first})")
    configs = [config_from_args(args, seed=first + i) for i in range(args.count)]
    for cfg in configs:
        validate_config(cfg)
    out_dir = Path(args.out_dir) if args.out_dir else None
    if out_dir is not None:
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out-dir: cannot create {out_dir}: {exc.strerror}") from None
    for cfg in configs:
        doc = generate_instance(cfg)
        if out_dir is not None:
            target = out_dir / f"{doc['name']}.json"
        else:
            target = Path(args.output) if args.output else None
        if target is None:
            sys.stdout.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
            sys.stdout.flush()
        else:
            try:
                write_json_atomic(target, doc)
            except OSError as exc:
                raise InputError(f"--output: cannot write {target}: {exc.strerror}") from None
            print(f"{target}: {doc['name']}: {cfg.num_tasks} tasks, {cfg.num_agvs} AGVs, {cfg.map} map",
                  file=sys.stderr)
    return 0


def _main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_sched.generate --bench-compile``: the compile benchmark."""
    p = argparse.ArgumentParser(prog="python -m hybrid_sched.generate",
                                description="Benchmark compile_instance on a generated warehouse instance.")
    p.add_argument("--bench-compile", action="store_true", required=True)
    p.add_argument("--rows", type=int, default=100)
    p.add_argument("--cols", type=int, default=100)
    p.add_argument("--tasks", type=int, default=200)
    p.add_argument("--agvs", type=int, default=20)
    p.add_argument("--storage-fraction", type=float, default=0.5)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    result = bench_compile(a.rows, a.cols, a.tasks, a.agvs, a.storage_fraction, a.repeats, a.seed)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
