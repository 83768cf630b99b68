"""Seeded training instances for the dispatch environment.

The paper-like scenario of ``ippo.md`` section 4: a 20 x 20 warehouse grid of
1 m cells with shelf blocks on about a quarter of the cells, pickup points in
the aisles next to the shelves, drop stations and AGV depots on the border,
speed 1 m/s, releases spread over the first 60 s, due = release + U(1.2, 2.0)
x the task's own service time (loaded leg plus both services), zeta 1.2,
alpha 1, k 2, penalty exponents a = b = 2.

When ``hybrid_sched.generate`` offers a ``paper`` preset, :func:`make_sampler`
uses it; otherwise it falls back to :func:`sample_instance_dict`. Every
instance goes through :func:`hybrid_sched.instance.parse_instance` and
:func:`hybrid_sched.compiled.compile_instance`, so the environment only ever
sees validated instances. Generation is kept apart from the dynamics
(``rl.env``), RL4CO style.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from hybrid_sched.compiled import CompiledInstance, compile_instance
from hybrid_sched.instance import parse_instance

log = logging.getLogger(__name__)

GRID_SIZE = 20


def warehouse_grid(size: int = GRID_SIZE) -> list[str]:
    """Rows of a warehouse: 2-cell-deep shelf blocks between aisles, free border.

    About 25 % of the cells are shelves; the outer ring stays free (stations).
    """
    cells = [["." for _ in range(size)] for _ in range(size)]
    for r in range(2, size - 2):
        if (r - 2) % 3 == 2:  # every third row is a cross aisle
            continue
        for c in range(2, size - 2):
            if (c - 2) % 4 in (0, 1) and c != size // 2:  # 2-wide shelves, a middle aisle
                cells[r][c] = "@"
    return ["".join(row) for row in cells]


def _grid_spots(rows: list[str]) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(aisle cells next to a shelf, border cells)."""
    h, w = len(rows), len(rows[0])
    shelf_side, border = [], []
    for r in range(h):
        for c in range(w):
            if rows[r][c] != ".":
                continue
            if r in (0, h - 1) or c in (0, w - 1):
                border.append((r, c))
            elif any(0 <= r + dr < h and 0 <= c + dc < w and rows[r + dr][c + dc] == "@"
                     for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))):
                shelf_side.append((r, c))
    return shelf_side, border


def sample_instance_dict(
    rng: np.random.Generator,
    *,
    num_tasks: int | None = None,
    num_agvs: int | None = None,
    task_range: tuple[int, int] = (3, 20),
    agv_range: tuple[int, int] = (2, 5),
    mu: float = 1.0,
    name: str = "rl-sample",
) -> dict:
    """One instance dict (``hybrid-sched/instance@1``) of the paper-like scenario.

    Parameters
    ----------
    rng
        Source of all randomness.
    num_tasks, num_agvs
        Fixed sizes; drawn uniformly from ``task_range`` / ``agv_range`` (inclusive) when None.
    mu
        Penalty weight of ``P`` in the objective.
    """
    rows = warehouse_grid()
    shelf_side, border = _grid_spots(rows)
    n = int(rng.integers(task_range[0], task_range[1] + 1)) if num_tasks is None else int(num_tasks)
    m = int(rng.integers(agv_range[0], agv_range[1] + 1)) if num_agvs is None else int(num_agvs)
    cell = lambda rc: f"r{rc[0]}c{rc[1]}"  # noqa: E731
    # Depots on the bottom border, drop stations on the other three sides.
    depots = [rc for rc in border if rc[0] == len(rows) - 1]
    stations = [rc for rc in border if rc[0] != len(rows) - 1]
    agvs = [{"id": f"agv{i}", "start": cell(depots[int(rng.integers(len(depots)))]), "speed": 1.0}
            for i in range(m)]
    tasks = []
    for j in range(n):
        p = shelf_side[int(rng.integers(len(shelf_side)))]
        d = stations[int(rng.integers(len(stations)))]
        release = round(float(rng.uniform(0.0, 60.0)), 1)
        ps = round(float(rng.uniform(1.0, 3.0)), 1)
        ds = round(float(rng.uniform(1.0, 3.0)), 1)
        loaded = abs(p[0] - d[0]) + abs(p[1] - d[1])  # lower bound; the grid detour is small
        due = round(release + float(rng.uniform(1.2, 2.0)) * (loaded + ps + ds), 1)
        tasks.append({"id": f"t{j}", "pickup": cell(p), "delivery": cell(d), "release": release, "due": due,
                      "pickup_service": ps, "delivery_service": ds, "weight": 1.0})
    return {
        "format": "hybrid-sched/instance@1",
        "name": name,
        "time_unit": "s",
        "map": {"grid": rows},
        "agvs": agvs,
        "tasks": tasks,
        "objective": {"makespan": 1.0, "mean_completion": 0.5, "distance": 0.0,
                      "tardiness": {"alpha": 1.0, "k": 2}},
        "constraints": {"zeta": 1.2, "balance": "soft", "deadlines": "soft", "return_to_start": False,
                        "penalty": {"mu": mu, "a": 2, "b": 2}},
    }


def sample_instance(rng: np.random.Generator, **kwargs) -> CompiledInstance:
    """Sample, parse and compile one instance (see :func:`sample_instance_dict`)."""
    doc = sample_instance_dict(rng, **kwargs)
    return compile_instance(parse_instance(doc, doc["name"]), doc["name"])


@dataclass(frozen=True)
class SamplerSpec:
    """Distribution of training instances.

    Attributes
    ----------
    task_range, agv_range
        Inclusive ranges of the number of tasks and AGVs.
    source
        ``"auto"`` (``hybrid_sched.generate`` paper preset when available,
        else the built-in sampler), ``"builtin"`` or ``"generate"``.
    """

    task_range: tuple[int, int] = (3, 20)
    agv_range: tuple[int, int] = (2, 5)
    source: str = "builtin"


def make_sampler(spec: SamplerSpec = SamplerSpec()) -> Callable[[np.random.Generator], CompiledInstance]:
    """A function ``rng -> CompiledInstance`` drawing from ``spec``."""
    if spec.source not in ("auto", "builtin", "generate"):
        raise ValueError(f"sampler.source: expected auto, builtin or generate, got {spec.source!r}")
    if spec.source in ("auto", "generate"):
        try:
            from hybrid_sched import generate as gen  # written in parallel; optional here

            sample = getattr(gen, "sample_paper_instance", None)
        except ImportError:
            sample = None
        if sample is not None:
            return lambda rng: sample(rng, task_range=spec.task_range, agv_range=spec.agv_range)
        if spec.source == "generate":
            raise ValueError("sampler.source: hybrid_sched.generate has no sample_paper_instance")
        log.info("hybrid_sched.generate has no paper sampler yet; using rl.sampling")
    return lambda rng: sample_instance(rng, task_range=spec.task_range, agv_range=spec.agv_range)


def sample_pool(seed: int, size: int, spec: SamplerSpec = SamplerSpec()) -> list[CompiledInstance]:
    """``size`` instances drawn with ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    sample = make_sampler(spec)
    return [sample(rng) for _ in range(size)]
