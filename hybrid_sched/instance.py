"""The instance: files and dicts parsed and checked into the domain objects.

Reading, parsing and writing are separate (as in vrplib): :func:`read_instance`
reads a file into a dict (guarded, see :mod:`hybrid_sched.jsonio`),
:func:`parse_instance` turns a dict into an :class:`Instance`, and
:func:`instance_to_dict` writes one back so that ``parse(to_dict(x)) == x``.

Types, ranges, defaults and unknown keys are checked by the pydantic models of
:mod:`hybrid_sched.schema` (a document they surely accept by its plain-Python
twin, :func:`hybrid_sched.schema.quick_instance`); this module adds the semantic rules of spec
section 2 (unique ids, node references, ``due >= release``, equal grid rows).
Reachability is checked when the instance is compiled
(:func:`hybrid_sched.compiled.compile_instance`, connected components, no
distances); :func:`load_instance` does both. The size caps
(:func:`hybrid_sched.schema.first_cap_exceeded`, docs/limits.md) are checked
first, on counts only. The dataclasses live in :mod:`hybrid_sched.model` and
are re-exported here.
"""

from __future__ import annotations

import math
import os
import re
from typing import Any

from hybrid_sched import schema
from hybrid_sched.compiled import CompiledInstance, compile_instance
from hybrid_sched.errors import InvalidInstanceError
from hybrid_sched.jsonio import read_json_file
from hybrid_sched.model import (  # noqa: F401  (the domain objects, re-exported from here as before)
    TIME_UNIT_SECONDS,
    Agv,
    Constraints,
    Edge,
    GridNodes,
    Instance,
    MapSpec,
    Mode,
    Node,
    Objective,
    Task,
    field_default,
)

_GRID_ID = re.compile(r"^r(0|[1-9][0-9]*)c(0|[1-9][0-9]*)$")
_GRID_FREE_OR_BLOCKED = str.maketrans("", "", ".@")  # translate() deletes the two legal characters

MAX_GRID_CELLS = schema.MAX_GRID_CELLS  # the caps live in schema.py (docs/limits.md states them)


def _fail(message: str, source: str | None) -> InvalidInstanceError:
    return InvalidInstanceError(message, source)


def _grid_map(rows: list[str], source: str | None) -> MapSpec:
    width = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != width:
            raise _fail(
                f"map.grid[{r}]: row has width {len(row)}, expected {width} like row 0 (rows must be equal)", source
            )
        if row.translate(_GRID_FREE_OR_BLOCKED):
            c, ch = next((c, ch) for c, ch in enumerate(row) if ch not in ".@")
            raise _fail(f"map.grid[{r}]: character {ch!r} at column {c} is not '.' (free) or '@' (blocked)", source)
    nodes = GridNodes(tuple(rows))
    if not len(nodes):
        raise _fail("map.grid: has no free cell", source)
    return MapSpec("grid", nodes, (), tuple(rows))


def _node_list(models: list[schema.NodeModel], source: str | None) -> tuple[Node, ...]:
    seen: dict[str, int] = {}
    nodes = []
    for i, n in enumerate(models):
        if n.id in seen:
            raise _fail(f"map.nodes[{i}].id: duplicate node id {n.id!r} (also map.nodes[{seen[n.id]}])", source)
        seen[n.id] = i
        nodes.append(Node(n.id, n.x, n.y))
    return tuple(nodes)


def _build_map(m: Any, kind: str, source: str | None) -> MapSpec:
    """The map of a checked document; ``kind`` is its form (:func:`hybrid_sched.schema.map_kind`)."""
    if kind == "grid":
        return _grid_map(list(m.grid), source)
    nodes = _node_list(m.nodes, source)
    if kind == "euclidean":
        return MapSpec("euclidean", nodes)
    coords = {n.id: n for n in nodes}
    edges = []
    for i, e in enumerate(m.edges):
        for end, ref in (("from", e.from_), ("to", e.to)):
            if ref not in coords:
                raise _fail(f"map.edges[{i}].{end}: unknown node {ref!r}", source)
        if e.length is None:
            a, b = coords[e.from_], coords[e.to]
            if math.hypot(a.x - b.x, a.y - b.y) <= 0.0:
                raise _fail(
                    f"map.edges[{i}].length: missing, and the default Euclidean distance of "
                    f"{e.from_!r} and {e.to!r} is 0 (length must be > 0)",
                    source,
                )
        edges.append(Edge(e.from_, e.to, e.length, e.bidirectional))
    return MapSpec("graph", nodes, tuple(edges))


def _node_checker(mp: MapSpec):
    if mp.kind == "grid":
        assert mp.grid is not None
        rows = mp.grid

        def check(ref: str) -> str | None:
            m = _GRID_ID.match(ref)
            if not m:
                return "is not a grid cell id of the form r{row}c{col}"
            r, c = int(m.group(1)), int(m.group(2))
            if r >= len(rows) or c >= len(rows[0]):
                return f"is outside the {len(rows)} x {len(rows[0])} grid"
            if rows[r][c] != ".":
                return "is a blocked cell ('@')"
            return None

        return check
    ids = {n.id for n in mp.nodes}
    return lambda ref: None if ref in ids else "is not a node of the map"


def parse_instance(data: Any, source: str | None = None) -> Instance:
    """Turn a parsed JSON document into an :class:`Instance`.

    Parameters
    ----------
    data
        The JSON document (a dict).
    source
        Where it came from, for error messages.

    Raises
    ------
    InvalidInstanceError
        With one line naming the field, the value and what was expected.
    """
    if not isinstance(data, dict):
        raise _fail(f"(top level): expected a JSON object, got {type(data).__name__}", source)
    over = schema.first_cap_exceeded(data)  # counts only: before the per-field checks (linear, seconds)
    if over:
        raise _fail(over, source)
    m = schema.quick_instance(data)  # plain Python, without pydantic (start-up); None: the models decide
    if m is None:
        model = schema.InstanceModel  # made here, on first use
        try:
            m = model.model_validate(data)
        except schema.ValidationError as exc:
            raise _fail(schema.first_error_message(exc, data), source) from None

    mp = _build_map(m.map, schema.map_kind(data["map"]), source)
    check = _node_checker(mp)

    agvs = []
    seen: dict[str, int] = {}
    for i, a in enumerate(m.agvs):
        if a.id in seen:
            raise _fail(f"agvs[{i}].id: duplicate AGV id {a.id!r} (also agvs[{seen[a.id]}])", source)
        seen[a.id] = i
        why = check(a.start)
        if why:
            raise _fail(f"agvs[{i}] ({schema.display_id(a.id)}).start: node {a.start!r} {why}", source)
        agvs.append(Agv(a.id, a.start, a.speed, a.available_at, a.max_distance))
    c = m.constraints
    if c.conflicts == "avoid":
        _check_shared_map(mp, m.agvs, source)

    tasks = []
    seen = {}
    for i, t in enumerate(m.tasks):
        if t.id in seen:
            raise _fail(f"tasks[{i}].id: duplicate task id {t.id!r} (also tasks[{seen[t.id]}])", source)
        seen[t.id] = i
        for field in ("pickup", "delivery"):
            ref = getattr(t, field)
            why = check(ref)
            if why:
                raise _fail(f"tasks[{i}] ({schema.display_id(t.id)}).{field}: node {ref!r} {why}", source)
        if t.due is not None and t.due < t.release:
            raise _fail(
                f"tasks[{i}] ({schema.display_id(t.id)}).due: must be >= release (got {t.due:g} < {t.release:g})",
                source,
            )
        tasks.append(
            Task(t.id, t.pickup, t.delivery, t.release, t.due, t.pickup_service, t.delivery_service, t.weight)
        )

    o = m.objective
    return Instance(
        name=m.name,
        map=mp,
        agvs=tuple(agvs),
        tasks=tuple(tasks),
        objective=Objective(o.makespan, o.mean_completion, o.distance, o.tardiness.alpha, o.tardiness.k),
        constraints=Constraints(
            c.zeta, c.balance, c.deadlines, c.return_to_start, c.penalty.mu, c.penalty.a, c.penalty.b,
            c.conflicts, c.clearance,
        ),
        time_unit=m.time_unit,
    )


def _check_shared_map(mp: MapSpec, agvs: list[schema.AgvModel], source: str | None) -> None:
    """The rules of ``conflicts: "avoid"`` (conflicts.md section 1): lanes to run on, pairwise different starts."""
    if mp.kind == "euclidean":
        raise _fail('constraints.conflicts: "avoid" needs a graph or grid map (a euclidean map has no lanes)',
                    source)
    first: dict[str, int] = {}
    for i, a in enumerate(agvs):
        if a.start in first:
            j = first[a.start]
            raise _fail(f"agvs[{i}] ({schema.display_id(a.id)}).start: node {a.start!r} is also the start of "
                        f"agvs[{j}] ({schema.display_id(agvs[j].id)}); with constraints.conflicts \"avoid\" "
                        "the starts must be pairwise different", source)
        first[a.start] = i


def instance_to_dict(inst: Instance) -> dict[str, Any]:
    """The instance as a JSON document of the format, every field explicit.

    ``conflicts`` and ``clearance`` are written when they differ from their defaults (``"off"``, 1), so that
    the files of instances without conflicts stay as they were before the keys existed.
    """
    mp = inst.map
    if mp.kind == "grid":
        map_doc: dict[str, Any] = {"grid": list(mp.grid or ())}
    else:
        map_doc = {"nodes": [{"id": n.id, "x": n.x, "y": n.y} for n in mp.nodes]}
        if mp.kind == "euclidean":
            map_doc = {"metric": "euclidean", **map_doc}
        else:
            map_doc["edges"] = [
                {"from": e.source, "to": e.target, **({"length": e.length} if e.length is not None else {}),
                 "bidirectional": e.bidirectional}
                for e in mp.edges
            ]
    o, c = inst.objective, inst.constraints
    return {
        "format": schema.INSTANCE_FORMAT,
        "name": inst.name,
        "time_unit": inst.time_unit,
        "map": map_doc,
        "agvs": [
            {"id": a.id, "start": a.start, "speed": a.speed, "available_at": a.available_at,
             "max_distance": a.max_distance}
            for a in inst.agvs
        ],
        "tasks": [
            {"id": t.id, "pickup": t.pickup, "delivery": t.delivery, "release": t.release, "due": t.due,
             "pickup_service": t.pickup_service, "delivery_service": t.delivery_service, "weight": t.weight}
            for t in inst.tasks
        ],
        "objective": {
            "makespan": o.makespan, "mean_completion": o.mean_completion, "distance": o.distance,
            "tardiness": {"alpha": o.alpha, "k": o.k},
        },
        "constraints": {
            "zeta": c.zeta, "balance": c.balance, "deadlines": c.deadlines,
            "return_to_start": c.return_to_start, "penalty": {"mu": c.mu, "a": c.a, "b": c.b},
            **_conflict_keys(c),
        },
    }


def _conflict_keys(c: Constraints) -> dict[str, Any]:
    """``conflicts``/``clearance`` for :func:`instance_to_dict`: both with ``"avoid"``, else what is not default."""
    out: dict[str, Any] = {}
    default_clearance = field_default(Constraints, "clearance")
    if c.conflicts != field_default(Constraints, "conflicts"):
        out = {"conflicts": c.conflicts, "clearance": c.clearance}
    elif c.clearance != default_clearance:
        out = {"clearance": c.clearance}
    return out


def read_instance(path: str | os.PathLike[str], *, deadline: float | None = None) -> Instance:
    """Read and parse an instance file (``-``: standard input, ended by ``deadline``); see :func:`load_instance`."""
    _check_file_size(path)
    return parse_instance(read_json_file(path, deadline=deadline), str(path))


def _check_file_size(path: str | os.PathLike[str]) -> None:
    """Refuse a regular file above :data:`schema.MAX_INSTANCE_BYTES` before reading it."""
    if str(path) == "-":
        return
    try:
        st = os.stat(path)
    except OSError:
        return  # the reader names the problem
    import stat

    if stat.S_ISREG(st.st_mode) and st.st_size > schema.MAX_INSTANCE_BYTES:
        raise _fail(f"file is {st.st_size:,} bytes, larger than the cap of {schema.MAX_INSTANCE_BYTES:,} bytes "
                    f"({schema.MAX_INSTANCE_BYTES // 2**20} MiB) for instance files (docs/limits.md)", str(path))


def load_instance(path: str | os.PathLike[str], *, deadline: float | None = None) -> CompiledInstance:
    """Read, parse and compile an instance file: the full check of spec section 2.

    Returns
    -------
    CompiledInstance
    """
    return compile_instance(read_instance(path, deadline=deadline), source=str(path))
