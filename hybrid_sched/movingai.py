"""Instances from MovingAI grid benchmarks: ``hybrid-sched convert-movingai``.

The MovingAI Lab's path-finding benchmarks (Stern et al., SoCS 2019) come as
a map file (``.map``) and scenario files (``.scen``). This module turns one
map and one scenario file into a ``hybrid-sched/instance@1`` grid instance
(spec section 2).

Map (``.map``, octile format)
    ``type octile`` / ``height H`` / ``width W`` / ``map``, then ``H`` rows of
    ``W`` characters; row ``y = 0`` comes first and ``x`` is the column. ``.``,
    ``G`` and ``S`` are passable, ``@``, ``O``, ``T`` and ``W`` are blocked;
    any other character is an error. The map becomes the instance's grid
    (``.`` free, ``@`` blocked), so the MovingAI cell ``(x, y)`` is the node
    ``r{y}c{x}``. Our grid is 4-connected with unit steps: distances are the
    4-connected ones, not the octile ``optimal_length`` of the scenario file
    (that field is read and checked to be a number, never used).
Scenario (``.scen``)
    ``version 1``, then rows of nine tab-separated fields ``bucket map width
    height start_x start_y goal_x goal_y optimal_length`` (runs of blanks are
    accepted in place of tabs when the map name has none). Every row is
    checked: the width and height must be the map's, both ends inside the map
    and on passable cells. The map-name field is kept but not compared with
    the map file's name (copies get renamed). CRLF line ends are accepted.

Which rows make what
    The rows are taken in file order (the MAPF practice of "the first k
    lines"), after dropping the first ``skip`` rows and, with ``buckets =
    (lo, hi)``, every row whose bucket is outside ``[lo, hi]`` (buckets group
    rows by octile path length, about 4 cells per bucket). The first
    ``num_tasks`` kept rows are the tasks (start = pickup, goal = delivery,
    task ``t{i}`` is the ``i``-th of them) and the *start* cells of the next
    ``num_agvs`` kept rows are the AGV starts (``agv{i}``). Every cell used
    must lie in the same 4-connected part of the map as the first pickup.

Times (deterministic in ``seed``)
    ``numpy.random.default_rng(seed).spawn(3)`` gives three independent
    streams, for the releases, the services and the due times. Services are
    U(``service``) each, rounded to 0.1; releases are U(0, horizon) rounded
    to 0.1 and sorted (task ids in release order). The task's own minimum
    service time is ``s = pickup_service + delivery_service + loaded
    distance / speed``; the default horizon is ``num_tasks * mean(s) /
    num_agvs`` rounded to 0.1 s: the fleet would just keep up with the
    arrivals if it never drove empty, so with the empty legs it falls behind
    and due times bind. Due = ``release + U(tightness) * s``, rounded up to
    0.1 (the rule of :mod:`hybrid_sched.generate`); ``tightness`` None: no
    due times. Weights are 1, every AGV has speed ``speed``, is available
    at 0 and has no range limit.

Objective
    The paper preset (:func:`hybrid_sched.generate.paper_config`): ``T_max +
    J + mu * P`` with alpha 1, k 2, zeta 1.2, soft balance and deadlines, mu
    100, penalty exponents a = b = 2; each can be overridden.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_sched.errors import InputError

log = logging.getLogger(__name__)

PASSABLE = frozenset(".GS")
"""MovingAI map characters an agent may stand on."""
BLOCKED = frozenset("@OTW")
"""MovingAI map characters that are obstacles."""
SCEN_FIELDS = ("bucket", "map", "width", "height", "start_x", "start_y", "goal_x", "goal_y", "optimal_length")
"""The nine fields of a scenario row, in order."""


# --- reading -----------------------------------------------------------------

@dataclass(frozen=True)
class MovingAIMap:
    """A MovingAI grid map.

    Attributes
    ----------
    width, height
        Columns and rows.
    rows
        The rows as in the file (row ``y = 0`` first).
    source
        The file it came from.
    """

    width: int
    height: int
    rows: tuple[str, ...]
    source: str

    def passable(self, x: int, y: int) -> bool:
        """Whether cell ``(x, y)`` (column, row) is passable."""
        return self.rows[y][x] in PASSABLE

    def grid(self) -> list[str]:
        """The rows in the instance format: ``.`` passable, ``@`` blocked."""
        table = str.maketrans({c: "." for c in PASSABLE} | {c: "@" for c in BLOCKED})
        return [row.translate(table) for row in self.rows]


@dataclass(frozen=True)
class ScenarioRow:
    """One start/goal pair of a scenario file.

    Attributes
    ----------
    line
        Its line number in the file (1-based; line 1 is ``version``).
    bucket
        The difficulty bucket (field 1).
    map_name
        The map file name (field 2).
    start, goal
        ``(x, y)`` cells (fields 5-8).
    optimal_length
        The octile shortest-path length (field 9), not used for distances.
    """

    line: int
    bucket: int
    map_name: str
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def _read_text(path: str | os.PathLike) -> str:
    src = str(path)
    try:
        with open(path, encoding="utf-8", newline=None) as fh:
            return fh.read()
    except FileNotFoundError:
        raise InputError("cannot read: no such file", src) from None
    except IsADirectoryError:
        raise InputError("cannot read: is a directory", src) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file (byte {exc.start} is not UTF-8)", src) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", src) from None


def _header_int(lines: list[str], index: int, key: str, source: str) -> int:
    where = f"line {index + 1} ({key})"
    if index >= len(lines):
        raise InputError(f"{where}: missing, expected '{key} N'", source)
    parts = lines[index].split()
    if len(parts) != 2 or parts[0].lower() != key:
        raise InputError(f"{where}: expected '{key} N', got {lines[index].strip()[:40]!r}", source)
    try:
        value = int(parts[1])
    except ValueError:
        raise InputError(f"{where}: expected an integer, got {parts[1][:20]!r}", source) from None
    if value < 1:
        raise InputError(f"{where}: must be >= 1, got {value}", source)
    return value


def parse_map(text: str, source: str = "<map>") -> MovingAIMap:
    """Parse the text of a MovingAI ``.map`` file.

    Raises
    ------
    InputError
        Naming the line (and the field or column) that breaks the format, or
        a map above :data:`hybrid_sched.instance.MAX_GRID_CELLS` cells.
    """
    from hybrid_sched.instance import MAX_GRID_CELLS

    lines = text.splitlines()
    if not lines or len(lines[0].split()) != 2 or lines[0].split()[0].lower() != "type":
        got = lines[0].strip()[:40] if lines else ""
        raise InputError(f"line 1 (type): expected 'type octile', got {got!r}", source)
    height = _header_int(lines, 1, "height", source)
    width = _header_int(lines, 2, "width", source)
    if width * height > MAX_GRID_CELLS:
        raise InputError(f"line 2-3 (height x width): {height} x {width} = {width * height:,} cells, above the "
                         f"cap of {MAX_GRID_CELLS:,} grid cells", source)
    if len(lines) < 4 or lines[3].strip().lower() != "map":
        got = lines[3].strip()[:40] if len(lines) > 3 else ""
        raise InputError(f"line 4: expected 'map', got {got!r}", source)
    body = lines[4:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) != height:
        raise InputError(f"line {4 + min(len(body), height) + 1}: the map has {len(body)} rows, expected "
                         f"height {height}", source)
    legal = PASSABLE | BLOCKED
    for y, row in enumerate(body):
        if len(row) != width:
            raise InputError(f"line {y + 5} (map row y={y}): has {len(row)} characters, expected width {width}",
                             source)
        bad = set(row) - legal
        if bad:
            x = min(row.index(c) for c in bad)
            raise InputError(f"line {y + 5} (map row y={y}): character {row[x]!r} at x={x} is neither passable "
                             f"('.', 'G', 'S') nor blocked ('@', 'O', 'T', 'W')", source)
    return MovingAIMap(width, height, tuple(body), source)


def read_map(path: str | os.PathLike) -> MovingAIMap:
    """Read and parse a MovingAI ``.map`` file (see :func:`parse_map`)."""
    return parse_map(_read_text(path), str(path))


def _scen_int(value: str, line: int, field: int, source: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise InputError(f"line {line} field {field + 1} ({SCEN_FIELDS[field]}): expected an integer, got "
                         f"{value[:20]!r}", source) from None


def parse_scenario(text: str, mp: MovingAIMap, source: str = "<scen>") -> list[ScenarioRow]:
    """Parse the text of a MovingAI ``.scen`` file and check every row against ``mp``.

    Raises
    ------
    InputError
        Naming the line and the field: a bad ``version`` line, a row without
        nine fields, a field that is not a number, a width or height other
        than the map's, a cell outside the map or on a blocked cell.
    """
    lines = text.splitlines()
    head = lines[0].split() if lines else []
    if len(head) != 2 or head[0].lower() != "version":
        got = lines[0].strip()[:40] if lines else ""
        raise InputError(f"line 1 (version): expected 'version 1', got {got!r}", source)
    try:
        float(head[1])
    except ValueError:
        raise InputError(f"line 1 (version): expected a version number, got {head[1][:20]!r}", source) from None
    rows: list[ScenarioRow] = []
    for i, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        fields = raw.split("\t")
        if len(fields) != 9:
            fields = raw.split()
        if len(fields) != 9:
            raise InputError(f"line {i}: expected 9 tab-separated fields ({' '.join(SCEN_FIELDS)}), got "
                             f"{len(fields)}", source)
        fields = [f.strip() for f in fields]
        bucket = _scen_int(fields[0], i, 0, source)
        width = _scen_int(fields[2], i, 2, source)
        height = _scen_int(fields[3], i, 3, source)
        if width != mp.width:
            raise InputError(f"line {i} field 3 (width): {width}, but the map {Path(mp.source).name} has width "
                             f"{mp.width}", source)
        if height != mp.height:
            raise InputError(f"line {i} field 4 (height): {height}, but the map {Path(mp.source).name} has "
                             f"height {mp.height}", source)
        coords = [_scen_int(fields[f], i, f, source) for f in (4, 5, 6, 7)]
        for f, value in zip((4, 5, 6, 7), coords):
            limit = mp.width if f in (4, 6) else mp.height
            if not 0 <= value < limit:
                dim = "width" if f in (4, 6) else "height"
                raise InputError(f"line {i} field {f + 1} ({SCEN_FIELDS[f]}): {value} is outside the map "
                                 f"({dim} {limit})", source)
        try:
            optimal = float(fields[8])
        except ValueError:
            raise InputError(f"line {i} field 9 (optimal_length): expected a number, got {fields[8][:20]!r}",
                             source) from None
        if not math.isfinite(optimal) or optimal < 0:
            raise InputError(f"line {i} field 9 (optimal_length): must be a finite number >= 0, got {fields[8]!r}",
                             source)
        start, goal = (coords[0], coords[1]), (coords[2], coords[3])
        for what, (x, y) in (("start", start), ("goal", goal)):
            if not mp.passable(x, y):
                raise InputError(f"line {i} ({what}_x, {what}_y): cell (x={x}, y={y}) is blocked "
                                 f"({mp.rows[y][x]!r}) on the map", source)
        rows.append(ScenarioRow(i, bucket, fields[1], start, goal, optimal))
    if not rows:
        raise InputError("no scenario rows after the version line", source)
    return rows


def read_scenario(path: str | os.PathLike, mp: MovingAIMap) -> list[ScenarioRow]:
    """Read and parse a MovingAI ``.scen`` file (see :func:`parse_scenario`)."""
    return parse_scenario(_read_text(path), mp, str(path))


# --- converting --------------------------------------------------------------

@dataclass(frozen=True)
class ConvertConfig:
    """The knobs of the conversion (CLI option in brackets)."""

    num_tasks: int
    """Tasks, one per scenario row (``--tasks``)."""
    num_agvs: int
    """AGVs, at the start cells of the rows after the tasks' (``--agvs``)."""
    seed: int = 0
    """Seed of the release, service and due-time streams (``--seed``)."""
    name: str | None = None
    """Instance name; default ``{scen stem}[-b{lo}-{hi}][-k{skip}]-t{N}a{M}-s{seed}`` (``--name``)."""
    skip: int = 0
    """Scenario rows dropped before the first task (``--skip``)."""
    buckets: tuple[int, int] | None = None
    """Keep only rows with ``lo <= bucket <= hi`` (``--buckets``)."""
    release_horizon: float | None = None
    """Releases U(0, H); None: ``num_tasks * mean own service time / num_agvs`` (``--release-horizon``)."""
    service: tuple[float, float] = (1.0, 3.0)
    """Pickup and delivery service times, each U(lo, hi) (``--service``)."""
    tightness: tuple[float, float] | None = (1.2, 2.0)
    """Due = release + U(lo, hi) x own service time; None: no due times (``--due-tightness``)."""
    speed: float = 1.0
    """Speed of every AGV in cells per second (``--speed``)."""
    alpha: float = 1.0
    """Tardiness price factor (``--alpha``)."""
    k: float = 2.0
    """Tardiness exponent (``--k``)."""
    zeta: float = 1.2
    """Balance factor (``--zeta``)."""
    mu: float = 100.0
    """Penalty factor (``--mu``)."""
    a: float = 2.0
    """Penalty exponent of inequalities (``--penalty-a``)."""
    b: float = 2.0
    """Penalty exponent of equalities (``--penalty-b``)."""


def _check_config(cfg: ConvertConfig) -> None:
    if cfg.num_tasks < 1:
        raise InputError(f"--tasks: must be >= 1 (got {cfg.num_tasks})")
    if cfg.num_agvs < 1:
        raise InputError(f"--agvs: must be >= 1 (got {cfg.num_agvs})")
    if cfg.seed < 0:
        raise InputError(f"--seed: must be >= 0 (got {cfg.seed})")
    if cfg.skip < 0:
        raise InputError(f"--skip: must be >= 0 (got {cfg.skip})")
    if cfg.buckets is not None and cfg.buckets[0] > cfg.buckets[1]:
        raise InputError(f"--buckets: LO must be <= HI (got {cfg.buckets[0]},{cfg.buckets[1]})")
    if cfg.release_horizon is not None and not (math.isfinite(cfg.release_horizon) and cfg.release_horizon >= 0):
        raise InputError(f"--release-horizon: must be a finite number >= 0 (got {cfg.release_horizon})")
    for option, rng in (("--service", cfg.service), ("--due-tightness", cfg.tightness)):
        if rng is not None and not (all(math.isfinite(v) and v >= 0 for v in rng) and rng[0] <= rng[1]):
            raise InputError(f"{option}: expected 0 <= LO <= HI (got {rng[0]},{rng[1]})")
    checks = (("--speed", cfg.speed, 0.0, True), ("--alpha", cfg.alpha, 0.0, False), ("--k", cfg.k, 1.0, False),
              ("--zeta", cfg.zeta, 1.0, False), ("--mu", cfg.mu, 0.0, False), ("--penalty-a", cfg.a, 1.0, False),
              ("--penalty-b", cfg.b, 1.0, False))
    for option, value, low, strict in checks:
        if not math.isfinite(value) or value < low or (strict and value <= low):
            raise InputError(f"{option}: must be {'>' if strict else '>='} {low:g} (got {value})")


def _cell(xy: tuple[int, int]) -> str:
    return f"r{xy[1]}c{xy[0]}"


def _number(x: float) -> float | int:
    return int(x) if float(x).is_integer() else float(x)


def default_name(scen_source: str, cfg: ConvertConfig) -> str:
    """``{scen stem}[-b{lo}-{hi}][-k{skip}]-t{N}a{M}-s{seed}``."""
    name = Path(scen_source).stem
    if cfg.buckets is not None:
        name += f"-b{cfg.buckets[0]}-{cfg.buckets[1]}"
    if cfg.skip:
        name += f"-k{cfg.skip}"
    return f"{name}-t{cfg.num_tasks}a{cfg.num_agvs}-s{cfg.seed}"


def select_rows(rows: Sequence[ScenarioRow], cfg: ConvertConfig,
                source: str = "<scen>") -> tuple[list[ScenarioRow], list[ScenarioRow]]:
    """The task rows and the AGV rows (see the module docstring).

    Raises
    ------
    InputError
        When the scenario has fewer usable rows than ``num_tasks + num_agvs``.
    """
    kept = [r for r in rows[cfg.skip:]
            if cfg.buckets is None or cfg.buckets[0] <= r.bucket <= cfg.buckets[1]]
    need = cfg.num_tasks + cfg.num_agvs
    if len(kept) < need:
        where = f"after --skip {cfg.skip}" + (f" and --buckets {cfg.buckets[0]},{cfg.buckets[1]}"
                                              if cfg.buckets is not None else "")
        raise InputError(f"--tasks/--agvs: {len(kept)} usable scenario rows {where}, need {need} "
                         f"({cfg.num_tasks} tasks + {cfg.num_agvs} AGVs)", source)
    return kept[:cfg.num_tasks], kept[cfg.num_tasks:need]


def _check_connected(mp: MovingAIMap, used: Sequence[tuple[ScenarioRow, str, tuple[int, int]]], source: str) -> None:
    import numpy as np
    from scipy import ndimage

    free = np.array([[c in PASSABLE for c in row] for row in mp.rows], dtype=bool)
    labels, _ = ndimage.label(free)  # the default structure is 4-connectivity
    first_row, first_what, (x0, y0) = used[0]
    part = labels[y0, x0]
    for row, what, (x, y) in used:
        if labels[y, x] != part:
            raise InputError(f"line {row.line} ({what}): cell (x={x}, y={y}) is not 4-connected to the "
                             f"{first_what} (x={x0}, y={y0}) of line {first_row.line}", source)


def convert(mp: MovingAIMap, rows: Sequence[ScenarioRow], cfg: ConvertConfig,
            scen_source: str = "<scen>") -> dict[str, Any]:
    """Build an instance dict from a parsed map and scenario.

    Parameters
    ----------
    mp
        The map (:func:`read_map`).
    rows
        The scenario rows (:func:`read_scenario`).
    cfg
        Sizes, seed, row selection, time and objective knobs.
    scen_source
        The scenario file, for the default name and error messages.

    Returns
    -------
    dict
        A ``hybrid-sched/instance@1`` document that parses and compiles.

    Raises
    ------
    InputError
        For a bad knob (naming its option) or too few or disconnected rows
        (naming the scenario line).
    """
    import numpy as np

    from hybrid_sched.generate import check_instance
    from hybrid_sched.schema import INSTANCE_FORMAT

    _check_config(cfg)
    task_rows, agv_rows = select_rows(rows, cfg, scen_source)
    used = [(r, "start", r.start) for r in task_rows] + [(r, "goal", r.goal) for r in task_rows]
    used += [(r, "start", r.start) for r in agv_rows]
    used.sort(key=lambda u: (u[0].line, u[1] == "goal"))
    _check_connected(mp, used, scen_source)

    n, m = cfg.num_tasks, cfg.num_agvs
    release_rng, service_rng, due_rng = np.random.default_rng(cfg.seed).spawn(3)
    lo, hi = cfg.service
    ps = np.clip(np.round(service_rng.uniform(lo, hi, n), 1), lo, hi)
    ds = np.clip(np.round(service_rng.uniform(lo, hi, n), 1), lo, hi)
    doc: dict[str, Any] = {
        "format": INSTANCE_FORMAT,
        "name": cfg.name or default_name(scen_source, cfg),
        "time_unit": "s",
        "map": {"grid": mp.grid()},
        "agvs": [{"id": f"agv{i}", "start": _cell(r.start), "speed": float(cfg.speed), "available_at": 0.0,
                  "max_distance": None} for i, r in enumerate(agv_rows)],
        "tasks": [{"id": f"t{t}", "pickup": _cell(r.start), "delivery": _cell(r.goal), "release": 0.0,
                   "due": None, "pickup_service": float(ps[t]), "delivery_service": float(ds[t]), "weight": 1.0}
                  for t, r in enumerate(task_rows)],
        "objective": {"makespan": 1.0, "mean_completion": 0.0, "distance": 0.0,
                      "tardiness": {"alpha": float(cfg.alpha), "k": _number(cfg.k)}},
        "constraints": {"zeta": float(cfg.zeta), "balance": "soft", "deadlines": "soft", "return_to_start": False,
                        "penalty": {"mu": float(cfg.mu), "a": _number(cfg.a), "b": _number(cfg.b)}},
    }
    t0 = time.perf_counter()
    ci = check_instance(doc)
    compile_s = time.perf_counter() - t0
    own = ps + ds + np.asarray(ci.loaded_dist, dtype=float) / float(cfg.speed)
    horizon = cfg.release_horizon
    if horizon is None:
        horizon = round(float(n * own.mean() / m), 1)
    release = np.sort(np.clip(np.round(release_rng.uniform(0.0, horizon, n), 1), 0.0, horizon))
    if cfg.tightness is not None:
        slack = due_rng.uniform(cfg.tightness[0], cfg.tightness[1], n)
        due = np.ceil(np.round((release + slack * own) * 10.0, 6)) / 10.0
    for t, task in enumerate(doc["tasks"]):
        task["release"] = float(release[t])
        task["due"] = float(due[t]) if cfg.tightness is not None else None
    check_instance(doc)
    log.info("converted %s: %d tasks, %d AGVs, %d x %d grid, %d key nodes, release horizon %.1f s, "
             "compile %.3f s", doc["name"], n, m, mp.height, mp.width, len(ci.key_nodes), horizon, compile_s)
    return doc


def convert_files(map_path: str | os.PathLike, scen_path: str | os.PathLike, cfg: ConvertConfig) -> dict[str, Any]:
    """:func:`convert` of a ``.map`` and a ``.scen`` file.

    Raises
    ------
    InputError
        For a missing or malformed file (naming it and the line) or a bad knob.
    """
    _check_config(cfg)
    mp = read_map(map_path)
    rows = read_scenario(scen_path, mp)
    return convert(mp, rows, cfg, str(scen_path))


# --- command line --------------------------------------------------------------

def _pair(option: str, text: str, cast=float, allow_none: bool = False):
    """A number or ``LO,HI`` (the parser of ``hybrid-sched generate``); ``None`` for ``none``."""
    from hybrid_sched.generate import _parse_range

    value = _parse_range(option, text, allow_none=allow_none, cast=cast)
    return None if value == "none" else value


def add_convert_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``hybrid-sched convert-movingai`` to ``p``."""
    p.add_argument("map", help="MovingAI map file (.map, octile format)")
    p.add_argument("scen", help="MovingAI scenario file (.scen, version 1) of that map")
    p.add_argument("--tasks", type=int, required=True, metavar="N", help="tasks: the first N usable scenario rows")
    p.add_argument("--agvs", type=int, required=True, metavar="M",
                   help="AGVs: at the start cells of the next M usable rows")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of releases, services, due times (default 0)")
    p.add_argument("--name", help="instance name (default {scen stem}-t{N}a{M}-s{S})")
    p.add_argument("--skip", type=int, default=0, metavar="K", help="drop the first K scenario rows (default 0)")
    p.add_argument("--buckets", metavar="LO,HI", help="use only rows with LO <= bucket <= HI")
    p.add_argument("--release-horizon", type=float, metavar="H",
                   help="releases U(0, H) (default N x mean own service time / M)")
    p.add_argument("--service", default="1,3", metavar="LO,HI", help="pickup/delivery service U(LO,HI) (default 1,3)")
    p.add_argument("--due-tightness", default="1.2,2.0", metavar="LO,HI",
                   help="due = release + U(LO,HI) x own service time (default 1.2,2.0); 'none' for no due times")
    p.add_argument("--speed", type=float, default=1.0, help="speed of every AGV, cells per second (default 1)")
    p.add_argument("--alpha", type=float, default=1.0, help="tardiness factor alpha (default 1)")
    p.add_argument("--k", type=float, default=2.0, help="tardiness exponent k (default 2, the paper's)")
    p.add_argument("--zeta", type=float, default=1.2, help="balance factor zeta (default 1.2, the paper's)")
    p.add_argument("--mu", type=float, default=100.0, help="penalty factor mu (default 100)")
    p.add_argument("--penalty-a", type=float, default=2.0, dest="a", help="inequality penalty exponent (default 2)")
    p.add_argument("--penalty-b", type=float, default=2.0, dest="b", help="equality penalty exponent (default 2)")
    p.add_argument("--out", "-o", help="write the instance here (default stdout)")


def config_from_args(args: argparse.Namespace) -> ConvertConfig:
    """The :class:`ConvertConfig` of parsed ``convert-movingai`` options."""
    buckets = None
    if args.buckets is not None:
        lo, hi = _pair("--buckets", args.buckets, cast=int)
        buckets = (int(lo), int(hi))
    return ConvertConfig(
        num_tasks=args.tasks, num_agvs=args.agvs, seed=args.seed, name=args.name, skip=args.skip,
        buckets=buckets, release_horizon=args.release_horizon, service=_pair("--service", args.service),
        tightness=_pair("--due-tightness", args.due_tightness, allow_none=True), speed=args.speed,
        alpha=args.alpha, k=args.k, zeta=args.zeta, mu=args.mu, a=args.a, b=args.b)


def cmd_convert(args: argparse.Namespace) -> int:
    """Run ``hybrid-sched convert-movingai``; return the exit code (0)."""
    from hybrid_sched.jsonio import write_json_atomic

    cfg = config_from_args(args)
    doc = convert_files(args.map, args.scen, cfg)
    if args.out:
        try:
            write_json_atomic(args.out, doc)
        except OSError as exc:
            raise InputError(f"--out: cannot write: {exc.strerror}", args.out) from None
        print(f"{args.out}: {doc['name']}: {cfg.num_tasks} tasks, {cfg.num_agvs} AGVs, "
              f"{len(doc['map']['grid'])} x {len(doc['map']['grid'][0])} grid", file=sys.stderr)
    else:
        sys.stdout.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        sys.stdout.flush()
    return 0
