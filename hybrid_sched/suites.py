"""Held-out test suites and tuning suites: a sampler over every setting of the format, and seed ranges.

The shipped suites fall in two groups. *Tuning* suites (``instances/tuning/``
and the older ``instances/{tiny,small,paper,medium,large,warehouse}``) are the
ones a solver's constants, a policy's training and any other choice may be
tuned on. *Test* suites (``instances/test/``) are generated from seeds of
:data:`TEST_SEEDS`, which nothing else draws from, and are used for reporting
only. :func:`is_test_seed` tells the two apart; the ranges are disjoint
(``tests/hybrid_sched/test_suites.py`` holds it).

The distribution of :func:`sample_config`
---------------------------------------
Every draw comes from the ``rng`` given, in a fixed order, so the same seed
gives the same configuration. With ``n`` tasks and ``m`` AGVs:

map form
    warehouse grid 1/2, graph 1/4, euclidean 1/4. Sizes grow with ``n``
    (:data:`_TIERS`): warehouse rows x cols from 12-20 x 16-20 (up to 12
    tasks) to 100 x 100 (1000 tasks), shelf density U(0.15, 0.8 x the most
    the layout holds), storage work off 1/2, else U(0.2, 0.6) of the tasks;
    graph / euclidean 15-30 nodes on a square of side 50 up to 500-700 nodes
    on side 500; graph one-way share 0 (1/2) or U(0.1, 0.3), detour 1
    (1/2) or U(1, 1.3).
balance and deadlines
    each hard 1/4, soft 1/2, off 1/4, drawn independently. Hard balance
    loosens zeta to U(1.5, 2.5) (else U(1.1, 2.0)); hard deadlines loosen
    the due times (below) and spread the releases wider.
due tightness
    no due times 1/10; else due = release + U(lo, hi) x the task's own
    service time with lo U(1.0, 2.0), hi lo + U(0.5, 2.0) (hard deadlines:
    lo U(3.0, 5.0), hi lo + U(2.0, 4.0), and for 50 tasks or more both
    scaled by ``1 + log10(n / 10)``, as queues grow with the fleet's load).
objective
    the makespan, mean-completion and distance weights are each zero with
    probability 1/3 (makespan 1; mean completion 0.5 or 1; distance 0.05,
    0.1 or 0.5 when not zero), redrawn until one is not zero, so the
    objective of every schedule is positive (a geometric mean of ratios
    needs it); tardiness alpha 0 (1/5) or 0.5, 1 or 2; k 1 (2/5), 2
    (3/10) or non-integer U(1.1, 1.9) at 0.1 (3/10); penalty mu 10 or 100,
    exponents a, b each 1 or 2.
fleet
    speeds all 1 (1/2), U(0.8, 1.2) (1/4) or U(0.5, 1.5) (1/4);
    availability all 0 (3/5) or U(0, H) with H up to a tenth of the release
    horizon plus 5; depots ``ceil(m / 3)``; range limits off (3/4) or on,
    ``max_distance`` = U(0.8, 1.5) x the estimated distance per AGV (range
    is always soft in the format).
releases and services
    all tasks released at 0 (3/20; never with hard deadlines), else over ``[0, H]`` with ``H`` =
    U(0.3, 1.5) x the estimated work per AGV (hard deadlines: U(1.2, 2.0));
    services U(0, 2) or U(1, 3) each 1/2; weights 1 (1/2) or U(1, 3).
return to start
    on with probability 3/10.
time unit
    ``s`` 4/5, ``min`` 1/10, ``h`` 1/10 (drawn last; it changes only the
    throughput figure).

The estimated work per AGV is ``n / m`` tasks of two services and two legs of
the map's mean distance at the mean speed (warehouse: ``(rows + cols) / 3``;
graph and euclidean: ``0.52 x side``, graph edges x1.15).

Command line: ``python -m hybrid_sched.suites make SUITE OUT_DIR`` writes the
instances of a suite of :data:`SUITES` and its ``settings.csv``;
``python -m hybrid_sched.suites list`` names the suites and their seeds.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_sched.errors import InputError
from hybrid_sched.generate import GeneratorConfig, generate_instance, rack_blocks

TUNING_SEEDS = range(0, 1_000_000)
"""Seeds of tuning suites: the older suites' seeds (0-401) and ``instances/tuning/`` (500,000 up)."""
TRAINING_SEEDS = range(1_000_000, 7_000_000)
"""Seeds for training and validation pools drawn with this sampler."""
TEST_SEEDS = range(7_000_000, 8_000_000)
"""Seeds of the held-out test suites (``instances/test/``); nothing is tuned or trained on them."""

SEED_RANGES = {"tuning": TUNING_SEEDS, "training": TRAINING_SEEDS, "test": TEST_SEEDS}
"""The three disjoint seed ranges by purpose."""


def is_test_seed(seed: int) -> bool:
    """Whether ``seed`` belongs to the held-out test range :data:`TEST_SEEDS`."""
    return int(seed) in TEST_SEEDS


@dataclass(frozen=True)
class _Tier:
    """Map sizes for instances of up to ``max_tasks`` tasks."""

    max_tasks: int
    rows: tuple[int, int]
    cols: tuple[int, int]
    nodes: tuple[int, int]
    extent: float


_TIERS = (
    _Tier(20, (12, 20), (16, 20), (15, 30), 50.0),
    _Tier(100, (30, 40), (40, 60), (60, 100), 150.0),
    _Tier(400, (60, 100), (60, 100), (200, 300), 300.0),
    _Tier(10**9, (100, 100), (100, 100), (500, 700), 500.0),
)


def _tier(num_tasks: int) -> _Tier:
    return next(t for t in _TIERS if num_tasks <= t.max_tasks)


def _count(rng: np.random.Generator, value: int | tuple[int, int]) -> int:
    """An int, or one drawn uniformly from the inclusive pair."""
    if isinstance(value, tuple):
        return int(rng.integers(value[0], value[1] + 1))
    return int(value)


def _pick(rng: np.random.Generator, options: tuple, probs: tuple[float, ...]):
    return options[int(rng.choice(len(options), p=probs))]


def _r(x: float, digits: int = 1) -> float:
    return round(float(x), digits)


def sample_config(rng: np.random.Generator, num_tasks: int | tuple[int, int], num_agvs: int | tuple[int, int],
                  range_share: float = 0.25, **overrides: Any) -> GeneratorConfig:
    """Draw a generator configuration over every setting of the format (module docstring).

    Parameters
    ----------
    rng
        The only source of randomness; the draws are made in a fixed order.
    num_tasks, num_agvs
        A count, or an inclusive ``(lo, hi)`` pair to draw it from.
    range_share
        The probability of range limits (the suites' 1/4, which keeps their instances; a training pool may
        ask for more).
    **overrides
        :class:`~hybrid_sched.generate.GeneratorConfig` fields set after the
        draw (``seed`` and ``name`` among them). Without ``seed``, the
        generator's seed is drawn from :data:`TRAINING_SEEDS`.

    Returns
    -------
    GeneratorConfig
        Not yet validated: :func:`hybrid_sched.generate.generate_instance`
        validates it.

    Raises
    ------
    InputError
        For an override that is not a field of ``GeneratorConfig``.
    """
    fields = {f.name for f in dataclasses.fields(GeneratorConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise InputError(f"sample_config: {unknown[0]!r} is not a GeneratorConfig field")
    n = _count(rng, num_tasks)
    m = _count(rng, num_agvs)
    tier = _tier(n)
    cfg: dict[str, Any] = {"num_tasks": n, "num_agvs": m}

    # map
    form = _pick(rng, ("warehouse", "graph", "euclidean"), (0.5, 0.25, 0.25))
    cfg["map"] = form
    if form == "warehouse":
        rows = int(rng.integers(tier.rows[0], tier.rows[1] + 1))
        cols = int(rng.integers(tier.cols[0], tier.cols[1] + 1))
        most = sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in rack_blocks(rows, cols)) / (rows * cols)
        cfg.update(rows=rows, cols=cols, shelf_density=_r(rng.uniform(0.15, max(0.16, 0.8 * most)), 2),
                   storage_fraction=0.0 if rng.random() < 0.5 else _r(rng.uniform(0.2, 0.6), 2))
        mean_dist = (rows + cols) / 3.0
    else:
        num_nodes = int(rng.integers(tier.nodes[0], tier.nodes[1] + 1))
        cfg.update(num_nodes=num_nodes, extent=tier.extent)
        mean_dist = 0.52 * tier.extent
        if form == "graph":
            cfg["one_way"] = 0.0 if rng.random() < 0.5 else _r(rng.uniform(0.1, 0.3), 2)
            cfg["detour"] = (1.0, 1.0) if rng.random() < 0.5 else (1.0, _r(rng.uniform(1.05, 1.3), 2))
            mean_dist *= 1.15

    # constraint modes
    modes = ("hard", "soft", "off")
    balance = _pick(rng, modes, (0.25, 0.5, 0.25))
    deadlines = _pick(rng, modes, (0.25, 0.5, 0.25))
    cfg.update(balance=balance, deadlines=deadlines)
    cfg["zeta"] = _r(rng.uniform(1.5, 2.5) if balance == "hard" else rng.uniform(1.1, 2.0), 2)
    cfg["return_to_start"] = bool(rng.random() < 0.3)

    # objective: at least one of the three time/distance weights is not zero
    while True:
        w_mk = 0.0 if rng.random() < 1 / 3 else 1.0
        w_mc = 0.0 if rng.random() < 1 / 3 else float(rng.choice([0.5, 1.0]))
        w_d = 0.0 if rng.random() < 1 / 3 else float(rng.choice([0.05, 0.1, 0.5]))
        if w_mk or w_mc or w_d:
            break
    cfg.update(w_makespan=w_mk, w_mean_completion=w_mc, w_distance=w_d)
    cfg["alpha"] = 0.0 if rng.random() < 0.2 else float(rng.choice([0.5, 1.0, 2.0]))
    k_kind = _pick(rng, ("one", "two", "real"), (0.4, 0.3, 0.3))
    cfg["k"] = {"one": 1.0, "two": 2.0, "real": _r(rng.uniform(1.05, 1.95))}[k_kind]
    if cfg["k"] in (1.0, 2.0) and k_kind == "real":
        cfg["k"] = 1.5  # rounding met an integer: keep the draw non-integer
    cfg["mu"] = float(rng.choice([10.0, 100.0]))
    cfg["a"] = float(rng.choice([1.0, 2.0]))
    cfg["b"] = float(rng.choice([1.0, 2.0]))

    # fleet
    speed_kind = _pick(rng, ("one", "narrow", "wide"), (0.5, 0.25, 0.25))
    cfg["speed"] = {"one": (1.0, 1.0), "narrow": (0.8, 1.2), "wide": (0.5, 1.5)}[speed_kind]
    mean_speed = sum(cfg["speed"]) / 2.0

    # task stream
    service = (0.0, 2.0) if rng.random() < 0.5 else (1.0, 3.0)
    cfg["service"] = service
    cfg["weight"] = (1.0, 1.0) if rng.random() < 0.5 else (1.0, 3.0)
    task_time = 2.0 * sum(service) / 2.0 + 2.0 * mean_dist / mean_speed
    work_per_agv = n / m * task_time
    if rng.random() < 0.15 and deadlines != "hard":
        horizon = 0.0
    else:
        lo, hi = (1.2, 2.0) if deadlines == "hard" else (0.3, 1.5)
        horizon = _r(rng.uniform(lo, hi) * work_per_agv)
    cfg["release_horizon"] = horizon
    if rng.random() < 0.1:
        cfg["tightness"] = None
    else:
        if deadlines == "hard":
            lo = rng.uniform(3.0, 5.0)
            hi = lo + rng.uniform(2.0, 4.0)
            if n >= 50:
                scale = 1.0 + math.log10(n / 10.0)
                lo, hi = lo * scale, hi * scale
        else:
            lo = rng.uniform(1.0, 2.0)
            hi = lo + rng.uniform(0.5, 2.0)
        cfg["tightness"] = (_r(lo, 2), _r(hi, 2))
    cfg["available_at"] = (0.0, 0.0) if rng.random() < 0.6 else (0.0, _r(rng.uniform(0.0, 0.1 * horizon) + 5.0))
    if rng.random() < range_share:
        cfg["max_distance"] = _r(rng.uniform(0.8, 1.5) * n / m * 2.0 * mean_dist)
    else:
        cfg["max_distance"] = None

    seed = int(rng.integers(TRAINING_SEEDS.start, TRAINING_SEEDS.stop))
    cfg["seed"] = seed
    cfg["time_unit"] = _pick(rng, ("s", "min", "h"), (0.8, 0.1, 0.1))
    cfg.update(overrides)
    return GeneratorConfig(**cfg)


# --- the shipped suites --------------------------------------------------------

@dataclass(frozen=True)
class SuiteSpec:
    """One shipped suite: instance ``i`` has seed ``first_seed + i``."""

    name: str
    """Folder under ``instances/`` (``test/small``, ``tuning/t50``, ...)."""
    count: int
    """Number of instances."""
    num_tasks: int | tuple[int, int]
    """Tasks per instance, or an inclusive range."""
    num_agvs: int | tuple[int, int]
    """AGVs per instance, or an inclusive range."""
    first_seed: int
    """Seed of the first instance; the sampler's rng and the generator both use the instance's seed."""
    ranged: bool = False
    """Only configurations with range limits: the seeds from ``first_seed`` on whose sampled configuration has a
    ``max_distance`` (about 1 in 4), ``count`` of them."""

    @property
    def purpose(self) -> str:
        """``test`` or ``tuning``: the first part of the name."""
        return self.name.split("/")[0]

    def seeds(self) -> range:
        """The seeds the suite draws from, in order (a ``ranged`` suite: every seed scanned, kept or not)."""
        if self.ranged:
            return range(self.first_seed, _ranged_seeds(self)[-1] + 1)
        return range(self.first_seed, self.first_seed + self.count)

    def instance_seed(self, index: int) -> int:
        """The seed of instance ``index``."""
        return _ranged_seeds(self)[index] if self.ranged else self.first_seed + index


@functools.cache
def _ranged_seeds(spec: SuiteSpec) -> tuple[int, ...]:
    """The first ``spec.count`` seeds from ``spec.first_seed`` on whose sampled configuration has range limits."""
    kept: list[int] = []
    seed = spec.first_seed
    while len(kept) < spec.count:
        cfg = sample_config(np.random.default_rng(seed), spec.num_tasks, spec.num_agvs, seed=seed)
        if cfg.max_distance is not None:
            kept.append(seed)
        seed += 1
    return tuple(kept)


SUITES = {s.name: s for s in (
    SuiteSpec("tuning/small", 16, (8, 12), (2, 4), 500_000),
    SuiteSpec("tuning/t50", 8, 50, (5, 10), 510_000),
    SuiteSpec("tuning/t200", 8, 200, 20, 520_000),
    SuiteSpec("tuning/small-range", 24, (8, 12), (2, 4), 530_000, ranged=True),
    SuiteSpec("tuning/small-range2", 48, (8, 12), (2, 4), 540_000, ranged=True),
    SuiteSpec("test/small", 40, (8, 12), (2, 4), 7_000_000),
    SuiteSpec("test/t50", 12, 50, (5, 10), 7_010_000),
    SuiteSpec("test/t200", 8, 200, 20, 7_020_000),
    SuiteSpec("test/t1000", 6, 1000, 50, 7_030_000),
)}
"""Every suite :func:`make_suite` writes, by name."""


def suite_config(spec: SuiteSpec, index: int) -> GeneratorConfig:
    """The configuration of instance ``index`` of ``spec`` (rng and generator seeded with its seed)."""
    seed = spec.instance_seed(index)
    rng = np.random.default_rng(seed)
    cfg = sample_config(rng, spec.num_tasks, spec.num_agvs, seed=seed)
    short = {"warehouse": "wh", "graph": "graph", "euclidean": "euclid"}[cfg.map]
    name = f"{spec.name.replace('/', '-')}-{index + 1:02d}-{short}-t{cfg.num_tasks}a{cfg.num_agvs}-s{seed}"
    return dataclasses.replace(cfg, name=name)


SETTINGS_COLUMNS = (
    "instance", "seed", "map", "time_unit", "num_tasks", "num_agvs", "rows", "cols", "num_nodes", "shelf_density",
    "storage_fraction", "one_way", "detour", "balance", "zeta", "deadlines", "tightness", "release_horizon",
    "w_makespan", "w_mean_completion", "w_distance", "alpha", "k", "mu", "a", "b", "return_to_start",
    "max_distance", "speed", "available_at", "service", "weight",
)
"""Columns of a suite's ``settings.csv``."""


def settings_row(cfg: GeneratorConfig) -> dict[str, Any]:
    """One ``settings.csv`` row: the settings of ``cfg`` that vary between instances."""
    def fmt(value: Any) -> Any:
        if value is None:
            return "none"
        if isinstance(value, tuple):
            return f"{value[0]:g}-{value[1]:g}" if value[0] != value[1] else f"{value[0]:g}"
        if isinstance(value, float):
            return f"{value:g}"
        return value

    wh = cfg.map == "warehouse"
    row = {"instance": cfg.name, "seed": cfg.seed, "map": cfg.map, "num_tasks": cfg.num_tasks,
           "num_agvs": cfg.num_agvs, "rows": cfg.rows if wh else "", "cols": cfg.cols if wh else "",
           "num_nodes": "" if wh else cfg.num_nodes, "shelf_density": cfg.shelf_density if wh else "",
           "storage_fraction": cfg.storage_fraction if wh else "",
           "one_way": cfg.one_way if cfg.map == "graph" else "", "detour": cfg.detour if cfg.map == "graph" else ""}
    for col in SETTINGS_COLUMNS:
        if col not in row:
            row[col] = getattr(cfg, col)
    return {col: fmt(row[col]) for col in SETTINGS_COLUMNS}


def make_suite(spec: SuiteSpec, out_dir: Path) -> list[Path]:
    """Write every instance of ``spec`` to ``out_dir/NAME.json`` and its ``settings.csv``; return the paths."""
    from hybrid_sched.jsonio import write_json_atomic

    out_dir.mkdir(parents=True, exist_ok=True)
    paths, rows = [], []
    for index in range(spec.count):
        cfg = suite_config(spec, index)
        doc = generate_instance(cfg)
        path = out_dir / f"{doc['name']}.json"
        write_json_atomic(path, doc)
        paths.append(path)
        rows.append(settings_row(cfg))
        print(f"{path}: {cfg.num_tasks} tasks, {cfg.num_agvs} AGVs, {cfg.map} map", file=sys.stderr)
    with open(out_dir / "settings.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SETTINGS_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return paths


def _main(argv: list[str] | None = None) -> int:
    """``python -m hybrid_sched.suites {make SUITE OUT_DIR | list}``."""
    p = argparse.ArgumentParser(prog="python -m hybrid_sched.suites", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    mk = sub.add_parser("make", help="write the instances of a suite and its settings.csv")
    mk.add_argument("suite", choices=sorted(SUITES))
    mk.add_argument("out_dir")
    sub.add_parser("list", help="name the suites, their sizes and seeds")
    a = p.parse_args(argv)
    if a.command == "list":
        for spec in SUITES.values():
            seeds = spec.seeds()
            print(f"{spec.name}: {spec.count} instances, tasks {spec.num_tasks}, AGVs {spec.num_agvs}, "
                  f"seeds {seeds.start}-{seeds.stop - 1}")
        return 0
    try:
        make_suite(SUITES[a.suite], Path(a.out_dir))
    except (InputError, OSError) as exc:
        print(f"python -m hybrid_sched.suites: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(_main())
