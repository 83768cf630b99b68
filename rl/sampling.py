"""Seeded training instances for the dispatch environment.

The paper-like scenario of ``ippo.md`` section 4: a 20 x 20 warehouse grid of
1 m cells with shelf blocks on about a quarter of the cells, pickup points in
the aisles next to the shelves, drop stations and AGV depots on the border,
speed 1 m/s, releases spread over the first 60 s, due = release + U(1.2, 2.0)
x the task's own service time (loaded leg plus both services), zeta 1.2,
alpha 1, k 2, penalty exponents a = b = 2.

:func:`make_sampler` draws from ``hybrid_sched.generate`` (its ``paper``
preset, or a mix of it with varied scenarios) or from the built-in
:func:`sample_instance_dict`. Every
instance goes through :func:`hybrid_sched.instance.parse_instance` and
:func:`hybrid_sched.compiled.compile_instance`, so the environment only ever
sees validated instances. Generation is kept apart from the dynamics
(``rl.env``), RL4CO style.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance, compile_instance
from hybrid_sched.instance import parse_instance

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
        ``"builtin"`` (:func:`sample_instance_dict`), ``"paper"``
        (``hybrid_sched.generate`` paper preset with the task and AGV counts
        drawn from the ranges) or ``"mix"`` (half paper preset, half varied
        ``hybrid_sched.generate`` scenarios like ``instances/small``: warehouse
        grids of several sizes, graphs, euclidean maps, speeds, availability,
        return to start, ranges, weights, mean-completion and distance weights,
        other zeta, k and penalty exponents, hard and off modes) or ``"wide"``
        (every setting the instance format allows, drawn independently:
        :func:`wide_config`).
    """

    task_range: tuple[int, int] = (3, 20)
    agv_range: tuple[int, int] = (2, 5)
    source: str = "mix"
    range_share: float = 0.25
    """``"wide"``: the probability of range limits (``hybrid_sched.suites.sample_config``)."""


SOURCES = ("builtin", "paper", "mix", "wide")


def _varied_config(rng: np.random.Generator, spec: SamplerSpec):
    """A random ``GeneratorConfig`` in the spirit of ``instances/small/make.sh``."""
    from dataclasses import replace

    from hybrid_sched.generate import GeneratorConfig

    u = lambda: float(rng.random())  # noqa: E731
    kind = rng.choice(["warehouse", "graph", "euclidean"], p=[0.7, 0.15, 0.15])
    rows, cols = [(12, 16), (16, 20), (20, 20)][int(rng.integers(3))]
    cfg = GeneratorConfig(map=str(kind), num_tasks=int(rng.integers(spec.task_range[0], spec.task_range[1] + 1)),
                          num_agvs=int(rng.integers(spec.agv_range[0], spec.agv_range[1] + 1)),
                          seed=int(rng.integers(2**31)), rows=rows, cols=cols,
                          num_nodes=int(rng.integers(15, 31)), extent=50.0,
                          release_horizon=float(rng.choice([40.0, 50.0, 60.0])))
    changes: dict = {}
    if u() < 0.5:
        changes.update(k=2.0, zeta=1.2, a=2.0, b=2.0)
    elif u() < 0.4:
        changes.update(zeta=1.2)
    if u() < 0.2:
        changes["return_to_start"] = True
    if u() < 0.2:
        changes["speed"] = (0.8, 1.2)
    if u() < 0.15:
        changes["available_at"] = (0.0, 15.0)
    if u() < 0.15:
        changes["w_mean_completion"] = 0.5
    if u() < 0.15:
        changes["w_distance"] = float(rng.choice([0.05, 0.1]))
    if u() < 0.1:
        changes["max_distance"] = 150.0
    if u() < 0.15:
        changes["weight"] = (1.0, 3.0)
    if kind == "warehouse" and u() < 0.2:
        changes["storage_fraction"] = float(rng.choice([0.3, 0.4, 0.5]))
    r = u()
    if r < 0.1:
        changes["balance"] = "off"
    elif r < 0.15:
        changes.update(balance="hard", zeta=1.5)
    r = u()
    if r < 0.1:
        changes["deadlines"] = "off"
    elif r < 0.15:
        changes.update(deadlines="hard", tightness=(4.0, 8.0))
    return replace(cfg, **changes)


def _seed(rng: np.random.Generator) -> int:
    """A generator seed outside the held-out test seeds (``hybrid_sched.suites.is_test_seed`` where it exists)."""
    try:
        from hybrid_sched.suites import is_test_seed
    except ImportError:
        is_test_seed = None
    while True:
        seed = int(rng.integers(2**31))
        if is_test_seed is None or not is_test_seed(seed):
            return seed


def wide_config(rng: np.random.Generator, num_tasks: int, num_agvs: int, range_share: float = 0.25):
    """A ``GeneratorConfig`` with every setting of the instance format drawn independently.

    The three map forms; balance and deadlines each hard / soft / off; ``k`` 1, 2
    or non-integer; each objective weight zero or not; return to start; range
    limits; release spreads; due tightness; speeds, availability, task weights,
    ``zeta``, ``mu``, ``a``, ``b``. ``hybrid_sched.suites.sample_config`` is used
    instead where it exists (the project's one definition of the distribution).
    """
    try:
        from hybrid_sched.suites import sample_config
    except ImportError:
        sample_config = None
    if sample_config is not None:  # its seeds come from the training range (hybrid_sched.suites.TRAINING_SEEDS)
        return sample_config(rng, num_tasks, num_agvs, range_share=range_share)
    from hybrid_sched.generate import GeneratorConfig

    u = lambda: float(rng.random())  # noqa: E731
    pick = lambda *xs: xs[int(rng.integers(len(xs)))]  # noqa: E731
    kind = pick("warehouse", "warehouse", "graph", "euclidean")
    rows, cols = pick((10, 12), (12, 16), (16, 20), (20, 20), (24, 30))
    horizon = pick(0.0, 20.0, 40.0, 60.0, 120.0)
    cfg = dict(map=kind, num_tasks=num_tasks, num_agvs=num_agvs, seed=_seed(rng), rows=rows, cols=cols,
               num_nodes=int(rng.integers(12, 36)), extent=pick(30.0, 50.0, 100.0), release_horizon=horizon,
               storage_fraction=pick(0.0, 0.0, 0.3, 0.5) if kind == "warehouse" else 0.0,
               one_way=pick(0.0, 0.0, 0.2) if kind == "graph" else 0.0,
               detour=pick((1.0, 1.0), (1.0, 1.3)) if kind == "graph" else (1.0, 1.0),
               service=pick((1.0, 3.0), (0.0, 1.0), (2.0, 6.0)),
               tightness=pick(None, (1.2, 2.0), (1.5, 3.0), (2.0, 5.0), (4.0, 8.0)),
               weight=pick((1.0, 1.0), (1.0, 1.0), (1.0, 3.0), (0.5, 2.0)),
               speed=pick((1.0, 1.0), (1.0, 1.0), (0.8, 1.2), (0.5, 1.5)),
               available_at=pick((0.0, 0.0), (0.0, 0.0), (0.0, 15.0)),
               w_makespan=pick(1.0, 1.0, 0.0, 0.5, 2.0), w_mean_completion=pick(0.0, 0.0, 0.5, 1.0),
               w_distance=pick(0.0, 0.0, 0.05, 0.1, 0.5), alpha=pick(1.0, 1.0, 0.5, 2.0, 5.0),
               k=pick(1.0, 1.0, 2.0, 1.5, float(np.round(rng.uniform(1.0, 3.0), 2))),
               zeta=pick(1.1, 1.2, 1.5, 2.0), balance=pick("soft", "soft", "hard", "off"),
               deadlines=pick("soft", "soft", "hard", "off"), return_to_start=u() < 0.25,
               mu=pick(1.0, 10.0, 100.0), a=pick(1.0, 1.0, 2.0, 1.5), b=pick(1.0, 1.0, 2.0))
    if cfg["w_makespan"] == 0 and cfg["w_mean_completion"] == 0 and cfg["w_distance"] == 0 \
            and (cfg["deadlines"] == "off" or cfg["tightness"] is None):
        cfg["w_makespan"] = 1.0  # a plan needs something to optimise
    if cfg["deadlines"] == "hard" and (cfg["tightness"] is None or cfg["tightness"][0] < 4.0):
        cfg["tightness"] = (4.0, 8.0)  # hard deadlines the generator's instances can meet
    if u() < 0.15:  # range limits: a multiple of the map's size, loose enough to be met mostly
        cfg["max_distance"] = float(pick(1.5, 2.5, 4.0) * (rows + cols if kind == "warehouse" else 2 * cfg["extent"])
                                    * max(1.0, num_tasks / num_agvs))
    return GeneratorConfig(**cfg)


def make_sampler(spec: SamplerSpec = SamplerSpec()) -> Callable[[np.random.Generator], CompiledInstance]:
    """A function ``rng -> CompiledInstance`` drawing from ``spec``."""
    if spec.source not in SOURCES:
        raise ValueError(f"sampler.source: expected one of {SOURCES}, got {spec.source!r}")
    if spec.source == "builtin":
        return lambda rng: sample_instance(rng, task_range=spec.task_range, agv_range=spec.agv_range)
    from dataclasses import replace

    from hybrid_sched.generate import generate_instance, paper_config

    def paper(rng: np.random.Generator):
        cfg = paper_config(num_tasks=int(rng.integers(spec.task_range[0], spec.task_range[1] + 1)),
                           seed=int(rng.integers(2**31)))
        return replace(cfg, num_agvs=int(rng.integers(spec.agv_range[0], spec.agv_range[1] + 1)))

    def sample(rng: np.random.Generator) -> CompiledInstance:
        if spec.source == "wide":
            cfg = wide_config(rng, int(rng.integers(spec.task_range[0], spec.task_range[1] + 1)),
                              int(rng.integers(spec.agv_range[0], spec.agv_range[1] + 1)), spec.range_share)
        else:
            cfg = paper(rng) if spec.source == "paper" or rng.random() < 0.5 else _varied_config(rng, spec)
        doc = generate_instance(cfg)
        return compile_instance(parse_instance(doc, doc["name"]), doc["name"])

    return sample


def sample_pool(seed: int, size: int, spec: SamplerSpec = SamplerSpec()) -> list[CompiledInstance]:
    """``size`` instances drawn with ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    sample = make_sampler(spec)
    return [sample(rng) for _ in range(size)]


def _draw_field(rng: np.random.Generator, key: str, value, source: str):
    """One value of a generator-configuration field: fixed, ``{"choice": [...]}``, ``{"uniform": [lo, hi]}``
    or ``{"integers": [lo, hi]}`` (inclusive)."""
    from hybrid_sched.errors import InputError

    if not isinstance(value, dict):
        return tuple(value) if isinstance(value, list) else value
    if len(value) != 1 or next(iter(value)) not in ("choice", "uniform", "integers"):
        raise InputError(f"{key}: expected a value or one of {{choice | uniform | integers: [...]}}, got {value!r}",
                         source)
    how, arg = next(iter(value.items()))
    if not isinstance(arg, list) or not arg or (how != "choice" and len(arg) != 2):
        raise InputError(f"{key}.{how}: expected a list" + ("" if how == "choice" else " [low, high]"), source)
    if how == "choice":
        pick = arg[int(rng.integers(len(arg)))]
        return tuple(pick) if isinstance(pick, list) else pick
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in arg) or arg[0] > arg[1]:
        raise InputError(f"{key}.{how}: expected numbers low <= high, got {arg!r}", source)
    if how == "integers":
        return int(rng.integers(int(arg[0]), int(arg[1]) + 1))
    return round(float(rng.uniform(arg[0], arg[1])), 3)


def config_source_sampler(doc: dict, source: str) -> Callable[[np.random.Generator], CompiledInstance]:
    """``rng -> CompiledInstance`` from a JSON generator configuration: :class:`GeneratorConfig` fields, each a
    fixed value or ``{"choice": [...]}`` / ``{"uniform": [lo, hi]}`` / ``{"integers": [lo, hi]}``
    (``seed`` is drawn per instance). Unknown fields and values the generator refuses are errors naming them."""
    from dataclasses import fields

    from hybrid_sched.errors import InputError
    from hybrid_sched.generate import GeneratorConfig, generate_instance, validate_config

    if not isinstance(doc, dict):
        raise InputError("expected a JSON object of generator fields", source)
    known = {f.name for f in fields(GeneratorConfig)} - {"seed", "name"}
    for key in doc:
        if key not in known:
            raise InputError(f"{key}: not a generator field (expected one of {sorted(known)})", source)

    def sample(rng: np.random.Generator) -> CompiledInstance:
        values = {k: _draw_field(rng, k, v, source) for k, v in doc.items()}
        try:
            cfg = GeneratorConfig(**values, seed=_seed(rng))
            validate_config(cfg)
        except (TypeError, ValueError) as exc:
            raise InputError(f"generator configuration: {exc}", source) from None
        inst = generate_instance(cfg)
        return compile_instance(parse_instance(inst, inst["name"]), inst["name"])

    sample(np.random.default_rng(0))  # fail on a bad configuration before training starts
    return sample


def source_pool(source: str, seed: int, size: int, spec: SamplerSpec = SamplerSpec()) -> list[CompiledInstance]:
    """The training pool of ``hybrid-sched train --source``: every instance file of a folder (``size`` ignored),
    or ``size`` instances of a JSON generator configuration (:func:`config_source_sampler`) drawn with ``seed``.

    Raises
    ------
    InputError
        A missing source, a folder without instance files, a bad file or configuration (naming it).
    """
    from pathlib import Path

    from hybrid_sched.errors import InputError
    from hybrid_sched.instance import load_instance
    from hybrid_sched.jsonio import read_json_file

    path = Path(source)
    if path.is_dir():
        files = sorted(p for p in path.glob("*.json") if not p.name.endswith(".expected.json"))
        if not files:
            raise InputError("--source: the folder holds no instance files (*.json)", str(path))
        return [load_instance(p) for p in files]
    if not path.is_file():
        raise InputError("--source: no such file or folder", str(path))
    sample = config_source_sampler(read_json_file(str(path)), str(path))
    rng = np.random.default_rng(seed)
    return [sample(rng) for _ in range(size)]
