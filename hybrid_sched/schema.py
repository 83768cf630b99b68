"""The file formats as pydantic models: types, ranges, defaults, unknown keys.

These models check what a JSON Schema can say (spec sections 2 and 5):
strict types, ``extra="forbid"``, finite numbers, ranges and defaults. The
semantic rules (references between fields, reachability, ``due >= release``)
are checked on top in :mod:`hybrid_sched.instance`. The published JSON
Schemas in ``hybrid_sched/schemas/`` are generated from these models
(:func:`json_schemas`; rewrite them with ``python -m hybrid_sched.schema``)
and a test holds the files equal to them.

The models are made on first use (``schema.InstanceModel`` and the others are
module attributes built by :func:`_define_models`): importing pydantic and
making the models took 0.1-0.15 s of a ``solve`` on the quiet machine, which
``--time-limit`` counts. :func:`quick_instance` checks an instance document in
plain Python first and accepts only what the models accept, with the values
they would give; anything else (every bad file) goes to the models, whose
first error is the message, so the messages are theirs.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Annotated, Any, Literal

from hybrid_sched.model import Agv, Constraints, Objective, Task, field_default

if TYPE_CHECKING:
    from pydantic import ValidationError

INSTANCE_FORMAT = "hybrid-sched/instance@1"
SOLUTION_FORMAT = "hybrid-sched/solution@1"

MAX_MAGNITUDE = 1e9
"""Largest absolute value of any number of an instance (coordinates, lengths, times, weights).

The spec asks for finite numbers; finite is not enough: ``release = 1e308`` plus a
service overflows to infinity, ``speed = 1e-310`` makes every travel time infinite,
and ``tardiness ** k`` with ``k = 400`` raises OverflowError. With every number within
``1e9`` (31 years in seconds), speeds of at least :data:`MIN_SPEED` and exponents of
at most :data:`MAX_EXPONENT`, every figure of spec section 4 stays a finite float."""
MIN_SPEED = 1e-6
"""Slowest AGV speed accepted (length units per time unit)."""
MAX_EXPONENT = 8.0
"""Largest tardiness exponent ``k`` and penalty exponents ``a``, ``b`` (the paper uses 2)."""


# --- size caps (docs/limits.md) ------------------------------------------------
# Chosen so that every file within them is read, checked and given a schedule (or
# "unknown") within --time-limit 2 (the 1.1 T + 1 s bound) and 4 GB; the figures
# behind them are in benchmarks/large-inputs/results.md.
MAX_INSTANCE_BYTES = 12 * 1024 * 1024
"""Largest instance file (12 MiB): reading and checking a 12 MiB file takes about 1 s of CPU."""
MAX_TASKS = 20_000
"""Most tasks: the whole ``solve`` of 20,001 tasks (start-up, parsing, the rule plan, the evaluation,
the solution file) takes 2.2 s of CPU, of 50,000 tasks 4.3 s, over the 3.2 s of ``--time-limit 2``
(benchmarks/large-inputs/task-cap.md)."""
MAX_AGVS = 1_000
"""Most AGVs."""
MAX_NODES = 20_000
"""Most nodes of a graph or euclidean map (about 10 us of parsing per node or edge)."""
MAX_EDGES = 100_000
"""Most edges of a graph map."""
MAX_GRID_CELLS = 1_000_000
"""Largest grid map (rows x columns); its free cells are nodes, built as needed."""


def first_cap_exceeded(data: dict[str, Any]) -> str | None:
    """The first size cap a parsed document exceeds, as a one-line message, or None.

    Counts only (list lengths, grid rows times row 0's width), so it runs before
    the per-field checks, whose time grows with the file.
    """
    mp = data.get("map")
    counts: list[tuple[str, Any, int, str]] = [
        ("tasks", data.get("tasks"), MAX_TASKS, "tasks"), ("agvs", data.get("agvs"), MAX_AGVS, "AGVs")]
    if isinstance(mp, dict):
        counts += [
            ("map.nodes", mp.get("nodes"), MAX_NODES, "nodes"),
            ("map.edges", mp.get("edges"), MAX_EDGES, "edges"),
        ]
        grid = mp.get("grid")
        if isinstance(grid, list) and grid and isinstance(grid[0], str):
            cells = len(grid) * len(grid[0])
            if cells > MAX_GRID_CELLS:
                return (f"map.grid: {len(grid):,} rows x {len(grid[0]):,} columns = {cells:,} cells, above the "
                        f"cap of {MAX_GRID_CELLS:,} grid cells (docs/limits.md)")
            if len(grid) > MAX_GRID_CELLS:
                return f"map.grid: {len(grid):,} rows, above the cap of {MAX_GRID_CELLS:,} grid cells (docs/limits.md)"
    for field, value, cap, what in counts:
        if isinstance(value, list) and len(value) > cap:
            return f"{field}: {len(value):,} {what}, above the cap of {cap:,} {what} (docs/limits.md)"
    return None


Mode = Literal["hard", "soft", "off"]

METRIC_NAMES = (
    "makespan",
    "mean_agv_completion",
    "balance_ratio",
    "mean_completion",
    "mean_tardiness",
    "tardiness_penalty",
    "distance",
    "penalty",
    "objective",
    "throughput_per_hour",
)
CONFLICT_METRIC_NAMES = ("conflicts", "execution_delay")
"""The metrics of conflicts.md section 4, written only when ``constraints.conflicts`` is ``"avoid"``."""


def map_kind(value: Any) -> str:
    """The form of a ``map`` object: ``grid`` (it has ``grid``), ``euclidean`` (``metric``), else ``graph``.

    The models' discriminator: the map is validated as that form's model."""
    if isinstance(value, dict):
        if "grid" in value:
            return "grid"
        if "metric" in value:
            return "euclidean"
    return "graph"


_MODEL_NAMES = frozenset({
    "NonEmptyStr", "Coordinate", "NonNeg", "Positive", "Exponent", "NodeModel", "EdgeModel", "GraphMapModel",
    "GridMapModel", "EuclideanMapModel", "MapModel", "AgvModel", "TaskModel", "TardinessModel", "ObjectiveModel",
    "PenaltyModel", "ConstraintsModel", "InstanceModel", "ScheduledTaskModel", "TimedStayModel", "RouteModel",
    "ViolationModel", "MetricsModel", "SolutionModel",
})
"""The module attributes made by :func:`_define_models` on first use."""
_PYDANTIC_NAMES = frozenset({"ValidationError"})
"""pydantic's names, module attributes as before (``schema.ValidationError``)."""


def _define_models() -> dict[str, Any]:
    """The pydantic models of both formats (pydantic is imported here, on first use: see the module docstring)."""
    from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError  # noqa: F401

    class _Strict(BaseModel):
        model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True, defer_build=True)

    NonEmptyStr = Annotated[str, Field(min_length=1, max_length=256)]
    Coordinate = Annotated[float, Field(ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]
    NonNeg = Annotated[float, Field(ge=0, le=MAX_MAGNITUDE)]
    Positive = Annotated[float, Field(gt=0, le=MAX_MAGNITUDE)]
    Exponent = Annotated[float, Field(ge=1, le=MAX_EXPONENT)]

    class NodeModel(_Strict):
        id: NonEmptyStr
        x: Coordinate
        y: Coordinate

    class EdgeModel(_Strict):
        from_: NonEmptyStr = Field(alias="from")
        to: NonEmptyStr
        length: Positive | None = None
        bidirectional: bool = True

    class GraphMapModel(_Strict):
        nodes: Annotated[list[NodeModel], Field(min_length=1)]
        edges: list[EdgeModel]

    class GridMapModel(_Strict):
        grid: Annotated[list[Annotated[str, Field(min_length=1)]], Field(min_length=1)]

    class EuclideanMapModel(_Strict):
        metric: Literal["euclidean"]
        nodes: Annotated[list[NodeModel], Field(min_length=1)]

    MapModel = Annotated[
        Annotated[GraphMapModel, Tag("graph")]
        | Annotated[GridMapModel, Tag("grid")]
        | Annotated[EuclideanMapModel, Tag("euclidean")],
        Discriminator(map_kind),
    ]

    class AgvModel(_Strict):
        id: NonEmptyStr
        start: NonEmptyStr
        speed: Annotated[float, Field(ge=MIN_SPEED, le=MAX_MAGNITUDE)] = field_default(Agv, "speed")
        available_at: NonNeg = field_default(Agv, "available_at")
        max_distance: Positive | None = field_default(Agv, "max_distance")

    class TaskModel(_Strict):
        id: NonEmptyStr
        pickup: NonEmptyStr
        delivery: NonEmptyStr
        release: NonNeg = field_default(Task, "release")
        due: NonNeg | None = field_default(Task, "due")
        pickup_service: NonNeg = field_default(Task, "pickup_service")
        delivery_service: NonNeg = field_default(Task, "delivery_service")
        weight: Positive = field_default(Task, "weight")

    class TardinessModel(_Strict):
        alpha: NonNeg = field_default(Objective, "alpha")
        k: Exponent = field_default(Objective, "k")

    class ObjectiveModel(_Strict):
        makespan: NonNeg = field_default(Objective, "makespan")
        mean_completion: NonNeg = field_default(Objective, "mean_completion")
        distance: NonNeg = field_default(Objective, "distance")
        tardiness: TardinessModel = TardinessModel()

    class PenaltyModel(_Strict):
        mu: NonNeg = field_default(Constraints, "mu")
        a: Exponent = field_default(Constraints, "a")
        b: Exponent = field_default(Constraints, "b")

    class ConstraintsModel(_Strict):
        zeta: Annotated[float, Field(ge=1, le=MAX_MAGNITUDE)] = field_default(Constraints, "zeta")
        balance: Mode = field_default(Constraints, "balance")
        deadlines: Mode = field_default(Constraints, "deadlines")
        return_to_start: bool = field_default(Constraints, "return_to_start")
        penalty: PenaltyModel = PenaltyModel()
        conflicts: Literal["off", "avoid"] = field_default(Constraints, "conflicts")
        clearance: Positive = field_default(Constraints, "clearance")

    class InstanceModel(_Strict):
        format: Literal["hybrid-sched/instance@1"]
        name: NonEmptyStr
        time_unit: Literal["s", "min", "h"] = "s"
        map: MapModel
        agvs: Annotated[list[AgvModel], Field(min_length=1)]
        tasks: Annotated[list[TaskModel], Field(min_length=1)]
        objective: ObjectiveModel = ObjectiveModel()
        constraints: ConstraintsModel = ConstraintsModel()

    class ScheduledTaskModel(_Strict):
        task: NonEmptyStr
        pickup_start: float
        pickup_end: float
        delivery_start: float
        completion: float
        path: list[NonEmptyStr] | None = None

    TimedStayModel = Annotated[tuple[NonEmptyStr, float, float | None], Field(strict=False)]
    """One stay ``[node, arrive, depart]`` of a timed path (depart null: parked); the items stay strict."""

    class RouteModel(_Strict):
        agv: NonEmptyStr
        tasks: list[ScheduledTaskModel]
        timed_path: list[TimedStayModel] | None = None

    class ViolationModel(_Strict):
        constraint: Literal["balance", "deadline", "range", "assignment", "timetable", "conflict", "timed_path"]
        amount: float
        task: NonEmptyStr | None = None
        agv: NonEmptyStr | None = None
        kind: Literal["node", "head-on", "overtaking"] | None = None
        agvs: Annotated[list[NonEmptyStr], Field(min_length=2, max_length=2)] | None = None
        node: NonEmptyStr | None = None
        edge: Annotated[list[NonEmptyStr], Field(min_length=2, max_length=2)] | None = None
        times: Annotated[list[Annotated[list[float | None], Field(min_length=2, max_length=2)]],
                         Field(min_length=2, max_length=2)] | None = None
        detail: str | None = None

    class MetricsModel(_Strict):
        makespan: float
        mean_agv_completion: float
        balance_ratio: float
        mean_completion: float
        mean_tardiness: float
        tardiness_penalty: float
        distance: float
        penalty: float
        objective: float
        throughput_per_hour: float | None
        conflicts: Annotated[int, Field(ge=0)] | None = None
        execution_delay: float | None = None

    class SolutionModel(_Strict):
        model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True, defer_build=True)
        format: Literal["hybrid-sched/solution@1"]
        instance: NonEmptyStr
        solver: NonEmptyStr
        status: Literal["optimal", "feasible", "infeasible", "unknown"]
        objective: float | None
        bound: float | None
        runtime_s: Annotated[float, Field(ge=0)]
        seed: int
        routes: list[RouteModel]
        unassigned: list[NonEmptyStr]
        metrics: MetricsModel | None
        violations: list[ViolationModel]
        stats: dict[str, Any] = Field(default_factory=dict)
    made = {k: v for k, v in locals().items() if k in _MODEL_NAMES or k in _PYDANTIC_NAMES}
    for k, v in made.items():
        if isinstance(v, type) and issubclass(v, BaseModel):
            v.__qualname__ = k  # module attributes, as when they were defined at the top level (reprs, pickle)
    return made

_MADE_LOCK = threading.Lock()


def _models() -> dict[str, Any]:
    """The models and pydantic's names, made once (a lock: two threads must not make two sets of classes)."""
    with _MADE_LOCK:
        made = globals().get("_MADE")
        if made is None:
            made = _define_models()
            globals().update(made)
            globals()["_MADE"] = made
    return made


def __getattr__(name: str) -> Any:
    """The models (and ``ValidationError``), made when first asked for (PEP 562)."""
    if name in _MODEL_NAMES or name in _PYDANTIC_NAMES:
        return _models()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --- the plain-Python check of an instance document ---------------------------
# It accepts a document only when the models accept it, and gives the values they give (numbers as
# floats, defaults filled in); it gives None for anything it is not sure of, so that the models check
# that document and their first error is the message. tests/hybrid_sched/test_quick_schema.py holds
# both to the same verdict and values on every instance file and on mutations of them.

QUICK_MAX_ENTRIES = 50_000
"""Documents with more list entries (nodes, edges, grid rows, AGVs, tasks) go to the models: the check is
for start-up, where pydantic's import and model build cost more than the check (docs/limits.md sizes)."""

_TOP_KEYS = frozenset({"format", "name", "time_unit", "map", "agvs", "tasks", "objective", "constraints"})
_TOP_REQUIRED = frozenset({"format", "name", "map", "agvs", "tasks"})
_NODE_KEYS = frozenset({"id", "x", "y"})
_EDGE_KEYS = frozenset({"from", "to", "length", "bidirectional"})
_AGV_KEYS = frozenset({"id", "start", "speed", "available_at", "max_distance"})
_TASK_KEYS = frozenset({"id", "pickup", "delivery", "release", "due", "pickup_service", "delivery_service",
                        "weight"})
_OBJECTIVE_KEYS = frozenset({"makespan", "mean_completion", "distance", "tardiness"})
_TARDINESS_KEYS = frozenset({"alpha", "k"})
_CONSTRAINT_KEYS = frozenset({"zeta", "balance", "deadlines", "return_to_start", "penalty", "conflicts",
                              "clearance"})
_PENALTY_KEYS = frozenset({"mu", "a", "b"})
_MODES = frozenset({"hard", "soft", "off"})
_CONFLICT_MODES = frozenset({"off", "avoid"})
_TIME_UNITS = frozenset({"s", "min", "h"})


class _NotSure(Exception):
    """The quick check leaves this document to the models."""


def _text(value: Any, max_len: int | None = 256) -> str:
    """A string the models take: a ``str`` of 1 to ``max_len`` characters that UTF-8 can encode."""
    if type(value) is not str or not value or (max_len is not None and len(value) > max_len):
        raise _NotSure
    if not value.isascii():
        try:
            value.encode("utf-8")  # a lone surrogate (JSON "\ud800") is refused by pydantic-core
        except UnicodeEncodeError:
            raise _NotSure from None
    return value


def _number(value: Any, low: float, high: float, low_open: bool = False) -> float:
    """A number the models take (an int or a float, not a bool) within ``[low, high]`` (``(low, high]``)."""
    kind = type(value)
    if kind is not float and kind is not int:
        raise _NotSure
    x = float(value)
    if not (low < x if low_open else low <= x) or not x <= high:  # NaN fails too
        raise _NotSure
    return x


def _optional_number(obj: dict, key: str, default: Any, low: float, high: float, low_open: bool = False) -> Any:
    if key not in obj:
        return default
    value = obj[key]
    return None if value is None else _number(value, low, high, low_open)


def _field(obj: dict, key: str, default: Any, low: float, high: float, low_open: bool = False) -> Any:
    return _number(obj[key], low, high, low_open) if key in obj else default


def _keys(obj: Any, allowed: frozenset, required: frozenset = frozenset()) -> dict:
    if type(obj) is not dict or not obj.keys() <= allowed or not required <= obj.keys():
        raise _NotSure
    return obj


def _entries(value: Any, min_len: int = 1) -> list:
    if type(value) is not list or len(value) < min_len:
        raise _NotSure
    return value


def _choice(obj: dict, key: str, default: str, allowed: frozenset) -> str:
    if key not in obj:
        return default
    value = obj[key]
    if type(value) is not str or value not in allowed:
        raise _NotSure
    return value


def _flag(obj: dict, key: str, default: bool) -> bool:
    if key not in obj:
        return default
    value = obj[key]
    if type(value) is not bool:
        raise _NotSure
    return value


def _quick_nodes(nodes: Any) -> list[SimpleNamespace]:
    out = []
    for n in _entries(nodes):
        _keys(n, _NODE_KEYS, _NODE_KEYS)
        out.append(SimpleNamespace(id=_text(n["id"]), x=_number(n["x"], -MAX_MAGNITUDE, MAX_MAGNITUDE),
                                   y=_number(n["y"], -MAX_MAGNITUDE, MAX_MAGNITUDE)))
    return out


def _quick_map(mp: Any) -> SimpleNamespace:
    kind = map_kind(mp)
    if kind == "grid":
        _keys(mp, frozenset({"grid"}), frozenset({"grid"}))
        return SimpleNamespace(grid=[_text(row, None) for row in _entries(mp["grid"])])
    if kind == "euclidean":
        _keys(mp, frozenset({"metric", "nodes"}), frozenset({"metric", "nodes"}))
        if type(mp["metric"]) is not str or mp["metric"] != "euclidean":
            raise _NotSure
        return SimpleNamespace(metric="euclidean", nodes=_quick_nodes(mp["nodes"]))
    _keys(mp, frozenset({"nodes", "edges"}), frozenset({"nodes", "edges"}))
    nodes = _quick_nodes(mp["nodes"])
    edges = []
    for e in _entries(mp["edges"], 0):
        _keys(e, _EDGE_KEYS, frozenset({"from", "to"}))
        edges.append(SimpleNamespace(from_=_text(e["from"]), to=_text(e["to"]),
                                     length=_optional_number(e, "length", None, 0.0, MAX_MAGNITUDE, True),
                                     bidirectional=_flag(e, "bidirectional", True)))
    return SimpleNamespace(nodes=nodes, edges=edges)


def quick_instance(data: Any) -> SimpleNamespace | None:
    """``data`` checked as :class:`InstanceModel` checks it, in plain Python, or None when not sure.

    Returns
    -------
    SimpleNamespace or None
        The same attributes, values and defaults as ``InstanceModel.model_validate(data)`` (the map as the
        model of its form, :func:`map_kind`), for a document the model accepts; None for every other
        document and for one it does not decide (over :data:`QUICK_MAX_ENTRIES` list entries, a type the
        JSON reader does not make): check those with the model.
    """
    try:
        _keys(data, _TOP_KEYS, _TOP_REQUIRED)
        mp = data["map"]
        size = len(data["agvs"]) + len(data["tasks"])
        if type(mp) is dict:
            size += sum(len(mp[k]) for k in ("nodes", "edges", "grid") if type(mp.get(k)) is list)
        if size > QUICK_MAX_ENTRIES:
            return None
        if type(data["format"]) is not str or data["format"] != INSTANCE_FORMAT:
            return None
        name = _text(data["name"])
        time_unit = _choice(data, "time_unit", "s", _TIME_UNITS)
        the_map = _quick_map(mp)
        agvs = []
        for a in _entries(data["agvs"]):
            _keys(a, _AGV_KEYS, frozenset({"id", "start"}))
            agvs.append(SimpleNamespace(
                id=_text(a["id"]), start=_text(a["start"]),
                speed=_field(a, "speed", _AGV_SPEED, MIN_SPEED, MAX_MAGNITUDE),
                available_at=_field(a, "available_at", _AGV_AVAILABLE, 0.0, MAX_MAGNITUDE),
                max_distance=_optional_number(a, "max_distance", _AGV_RANGE, 0.0, MAX_MAGNITUDE, True)))
        tasks = []
        for t in _entries(data["tasks"]):
            _keys(t, _TASK_KEYS, frozenset({"id", "pickup", "delivery"}))
            tasks.append(SimpleNamespace(
                id=_text(t["id"]), pickup=_text(t["pickup"]), delivery=_text(t["delivery"]),
                release=_field(t, "release", _TASK_DEFAULTS["release"], 0.0, MAX_MAGNITUDE),
                due=_optional_number(t, "due", _TASK_DEFAULTS["due"], 0.0, MAX_MAGNITUDE),
                pickup_service=_field(t, "pickup_service", _TASK_DEFAULTS["pickup_service"], 0.0, MAX_MAGNITUDE),
                delivery_service=_field(t, "delivery_service", _TASK_DEFAULTS["delivery_service"], 0.0,
                                        MAX_MAGNITUDE),
                weight=_field(t, "weight", _TASK_DEFAULTS["weight"], 0.0, MAX_MAGNITUDE, True)))
        o = _keys(data.get("objective", {}), _OBJECTIVE_KEYS)
        td = _keys(o.get("tardiness", {}), _TARDINESS_KEYS)
        objective = SimpleNamespace(
            makespan=_field(o, "makespan", _OBJ_DEFAULTS["makespan"], 0.0, MAX_MAGNITUDE),
            mean_completion=_field(o, "mean_completion", _OBJ_DEFAULTS["mean_completion"], 0.0, MAX_MAGNITUDE),
            distance=_field(o, "distance", _OBJ_DEFAULTS["distance"], 0.0, MAX_MAGNITUDE),
            tardiness=SimpleNamespace(alpha=_field(td, "alpha", _OBJ_DEFAULTS["alpha"], 0.0, MAX_MAGNITUDE),
                                      k=_field(td, "k", _OBJ_DEFAULTS["k"], 1.0, MAX_EXPONENT)))
        c = _keys(data.get("constraints", {}), _CONSTRAINT_KEYS)
        p = _keys(c.get("penalty", {}), _PENALTY_KEYS)
        constraints = SimpleNamespace(
            zeta=_field(c, "zeta", _CON_DEFAULTS["zeta"], 1.0, MAX_MAGNITUDE),
            balance=_choice(c, "balance", _CON_DEFAULTS["balance"], _MODES),
            deadlines=_choice(c, "deadlines", _CON_DEFAULTS["deadlines"], _MODES),
            return_to_start=_flag(c, "return_to_start", _CON_DEFAULTS["return_to_start"]),
            penalty=SimpleNamespace(mu=_field(p, "mu", _CON_DEFAULTS["mu"], 0.0, MAX_MAGNITUDE),
                                    a=_field(p, "a", _CON_DEFAULTS["a"], 1.0, MAX_EXPONENT),
                                    b=_field(p, "b", _CON_DEFAULTS["b"], 1.0, MAX_EXPONENT)),
            conflicts=_choice(c, "conflicts", _CON_DEFAULTS["conflicts"], _CONFLICT_MODES),
            clearance=_field(c, "clearance", _CON_DEFAULTS["clearance"], 0.0, MAX_MAGNITUDE, True))
    except (_NotSure, KeyError, TypeError):
        return None
    return SimpleNamespace(format=INSTANCE_FORMAT, name=name, time_unit=time_unit, map=the_map, agvs=agvs,
                           tasks=tasks, objective=objective, constraints=constraints)


_AGV_SPEED = field_default(Agv, "speed")
_AGV_AVAILABLE = field_default(Agv, "available_at")
_AGV_RANGE = field_default(Agv, "max_distance")
_TASK_DEFAULTS = {k: field_default(Task, k) for k in ("release", "due", "pickup_service", "delivery_service",
                                                      "weight")}
_OBJ_DEFAULTS = {k: field_default(Objective, k) for k in ("makespan", "mean_completion", "distance", "alpha", "k")}
_CON_DEFAULTS = {k: field_default(Constraints, k) for k in ("zeta", "balance", "deadlines", "return_to_start",
                                                            "mu", "a", "b", "conflicts", "clearance")}


def display_id(value: str) -> str:
    """An id as shown in a one-line message: as is when printable, else escaped (no line breaks)."""
    return value if value.isprintable() else ascii(value)[1:-1]


def _label(node: Any) -> str | None:
    """The id that names a list entry in messages: ``id``, else ``agv`` or ``task``."""
    if isinstance(node, dict):
        for key in ("id", "agv", "task"):
            value = node.get(key)
            if isinstance(value, str) and value:
                return display_id(value)
    return None


def format_location(loc: tuple[Any, ...], data: Any = None) -> str:
    """Turn a pydantic error location into ``tasks[3] (t4).due`` style text."""
    out = ""
    node = data
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
            if isinstance(node, list) and 0 <= part < len(node):
                node = node[part]
                label = _label(node)
                if label is not None:
                    out += f" ({label})"
            else:
                node = None
        else:
            if i == 1 and loc[0] == "map" and part in ("graph", "grid", "euclidean"):
                continue  # the union tag pydantic adds after ``map``; the data has no such level
            out += f".{part}" if out else str(part)
            node = node.get(part) if isinstance(node, dict) else None
    return out or "(top level)"


def _expectation(err: Any) -> str:
    """What the field must be, in the words of the spec (``must be > 0``)."""
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind == "greater_than":
        return f"must be > {ctx['gt']:g}"
    if kind == "greater_than_equal":
        return f"must be >= {ctx['ge']:g}"
    if kind == "less_than_equal":
        return f"must be <= {ctx['le']:g}"
    if kind in ("float_type", "float_parsing"):
        return "must be a number"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "must be an integer"
    if kind == "finite_number":
        return "must be a finite number"
    if kind == "string_type":
        return "must be a string"
    if kind == "bool_type":
        return "must be true or false"
    if kind == "list_type":
        return "must be a JSON array"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return "must be a JSON object"
    if kind == "literal_error":
        return f"must be {ctx['expected']}"
    if kind == "too_short":
        n = ctx["min_length"]
        return f"must have at least {n} {'entry' if n == 1 else 'entries'}"
    if kind == "string_too_short":
        if ctx.get("min_length") == 1:
            return "must not be empty"
        return f"must have at least {ctx['min_length']} characters"
    if kind == "string_too_long":
        return f"must have at most {ctx['max_length']} characters"
    msg = str(err["msg"])
    return msg[0].lower() + msg[1:]


def _shown(value: Any) -> str:
    """A short JSON rendering of the offending value."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def first_error_message(exc: ValidationError, data: Any) -> str:
    """One line for the first validation error: field, value, what was expected.

    For example ``agvs[0] (agv1).speed: must be > 0 (got 0)`` or
    ``tasks[1] (t2).deadline: unknown key (not part of the format)``.
    """
    err = exc.errors(include_url=False)[0]
    where = format_location(tuple(err["loc"]), data)
    if err["type"] == "extra_forbidden":
        return f"{where}: unknown key (not part of the format)"
    if err["type"] == "missing":
        return f"{where}: required field is missing"
    return f"{where}: {_expectation(err)} (got {_shown(err.get('input'))})"


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schemas of the instance and solution formats, by file name."""
    models = _models()
    inst = models["InstanceModel"].model_json_schema(by_alias=True)
    inst["$id"] = "https://hybrid-sched.invalid/schemas/instance@1.json"
    inst["title"] = "hybrid-sched instance (format hybrid-sched/instance@1)"
    sol = models["SolutionModel"].model_json_schema(by_alias=True)
    sol["$id"] = "https://hybrid-sched.invalid/schemas/solution@1.json"
    sol["title"] = "hybrid-sched solution (format hybrid-sched/solution@1)"
    return {"instance.schema.json": inst, "solution.schema.json": sol}


def write_schemas(directory: str | os.PathLike[str]) -> list[Path]:
    """Write the JSON Schemas of :func:`json_schemas` into ``directory``.

    Returns
    -------
    list of Path
        The files written (``instance.schema.json``, ``solution.schema.json``).
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, doc in json_schemas().items():
        path = out / name
        path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        written.append(path)
    return written


SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"
"""Where the published schemas live (package data); ``python -m hybrid_sched.schema`` rewrites them."""


if __name__ == "__main__":
    import sys

    for written_path in write_schemas(sys.argv[1] if len(sys.argv) > 1 else SCHEMA_DIR):
        sys.stderr.write(f"wrote {written_path}\n")
