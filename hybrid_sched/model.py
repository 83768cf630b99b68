"""The domain objects of an instance: immutable dataclasses (spec section 2).

They hold no logic beyond their own fields. :mod:`hybrid_sched.instance` parses
files into them and :mod:`hybrid_sched.compiled` compiles them; both import
this module and neither imports the other's users back (no import circle:
``compiled`` used to import ``instance`` and ``instance`` imported ``compiled``
back inside ``load_instance``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Literal, overload

Mode = Literal["hard", "soft", "off"]
ConflictMode = Literal["off", "avoid"]
TIME_UNIT_SECONDS = {"s": 1.0, "min": 60.0, "h": 3600.0}


@dataclass(frozen=True)
class Node:
    """A map node with its coordinates."""

    id: str
    x: float
    y: float


class GridNodes(Sequence):
    """The free cells of a grid as :class:`Node` objects, made when asked for.

    A 1,000,000-cell grid as a tuple of ``Node`` objects took about 2 s and
    200 MB to parse; the rows are the data, the nodes a view of them (row-major
    order of the free cells, id ``r{row}c{col}``, x = col, y = row).
    """

    def __init__(self, rows: tuple[str, ...]):
        self.rows = rows
        self._count = sum(row.count(".") for row in rows)
        self._cells: tuple[int, ...] | None = None

    def __len__(self) -> int:
        return self._count

    def _index(self) -> tuple[int, ...]:
        if self._cells is None:
            w = len(self.rows[0])
            self._cells = tuple(r * w + c for r, row in enumerate(self.rows) for c, ch in enumerate(row) if ch == ".")
        return self._cells

    @overload
    def __getitem__(self, i: int) -> Node: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[Node, ...]: ...
    def __getitem__(self, i):
        cells = self._index()
        if isinstance(i, slice):
            return tuple(self[k] for k in range(*i.indices(len(cells))))
        r, c = divmod(cells[i], len(self.rows[0]))
        return Node(f"r{r}c{c}", float(c), float(r))

    def __iter__(self):
        for r, row in enumerate(self.rows):
            for c, ch in enumerate(row):
                if ch == ".":
                    yield Node(f"r{r}c{c}", float(c), float(r))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, GridNodes):
            return self.rows == other.rows
        if isinstance(other, tuple):
            return tuple(self) == other
        return NotImplemented

    def __hash__(self) -> int:
        return hash(self.rows)

    def __repr__(self) -> str:
        return f"GridNodes({len(self)} free cells of {len(self.rows)} x {len(self.rows[0])})"

    def position(self, node_id: str) -> tuple[float, float]:
        """``(x, y)`` of the free cell ``node_id`` (``r{row}c{col}``) without making every node."""
        r, sep, c = node_id[1:].partition("c")
        if not (node_id[:1] == "r" and sep and r.isdigit() and c.isdigit()):
            raise KeyError(node_id)
        row, col = int(r), int(c)
        if not (row < len(self.rows) and col < len(self.rows[row]) and self.rows[row][col] == "."):
            raise KeyError(node_id)
        return float(col), float(row)


def node_positions(nodes: Sequence[Node], ids: Sequence[str]) -> list[tuple[float, float]]:
    """``(x, y)`` of each node of ``ids`` (a grid's cells are read from their ids, not from a dict of every cell)."""
    if isinstance(nodes, GridNodes):
        return [nodes.position(k) for k in ids]
    xy = {nd.id: (nd.x, nd.y) for nd in nodes}
    return [xy[k] for k in ids]


@dataclass(frozen=True)
class Edge:
    """A map edge; ``length`` None means the Euclidean distance of its ends."""

    source: str
    target: str
    length: float | None
    bidirectional: bool


@dataclass(frozen=True)
class MapSpec:
    """The map in one of three forms: ``graph``, ``grid`` or ``euclidean``.

    For a grid, ``grid`` holds the rows and ``nodes`` the free cells
    (id ``r{row}c{col}``, x = col, y = row); ``edges`` is empty for grid and
    euclidean maps, whose connections are implied.
    """

    kind: Literal["graph", "grid", "euclidean"]
    nodes: Sequence[Node]  # a tuple; for a grid, a :class:`GridNodes` view of the rows
    edges: tuple[Edge, ...] = ()
    grid: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Agv:
    """A vehicle: start node, speed (length per time unit), availability, range."""

    id: str
    start: str
    speed: float = 1.0
    available_at: float = 0.0
    max_distance: float | None = None


@dataclass(frozen=True)
class Task:
    """A transport task from ``pickup`` to ``delivery``."""

    id: str
    pickup: str
    delivery: str
    release: float = 0.0
    due: float | None = None
    pickup_service: float = 0.0
    delivery_service: float = 0.0
    weight: float = 1.0


@dataclass(frozen=True)
class Objective:
    """Weights of ``F`` (spec section 4) and the tardiness price ``alpha * T^k``."""

    makespan: float = 1.0
    mean_completion: float = 0.0
    distance: float = 0.0
    alpha: float = 1.0
    k: float = 1.0


@dataclass(frozen=True)
class Constraints:
    """Balance, deadlines, return to start, the penalty-degree settings, and conflicts (conflicts.md section 1).

    ``conflicts`` ``"off"``: AGVs never interact (problem.md); ``"avoid"``: every
    schedule is a collision-free execution on the map, a node staying blocked
    for ``clearance`` time units after an AGV has left it.
    """

    zeta: float = 1.5
    balance: Mode = "soft"
    deadlines: Mode = "soft"
    return_to_start: bool = False
    mu: float = 100.0
    a: float = 1.0
    b: float = 1.0
    conflicts: ConflictMode = "off"
    clearance: float = 1.0


@dataclass(frozen=True)
class Instance:
    """A validated instance (spec section 2). Immutable: vary with ``dataclasses.replace``."""

    name: str
    map: MapSpec
    agvs: tuple[Agv, ...]
    tasks: tuple[Task, ...]
    objective: Objective = Objective()
    constraints: Constraints = Constraints()
    time_unit: Literal["s", "min", "h"] = "s"

    @property
    def num_agvs(self) -> int:
        return len(self.agvs)

    @property
    def num_tasks(self) -> int:
        return len(self.tasks)


def field_default(cls: type, name: str):
    """The default of field ``name`` of dataclass ``cls``: the one definition of every instance default.

    The file models (:mod:`hybrid_sched.schema`) and the generator's settings
    (:mod:`hybrid_sched.generate`) read their defaults here, so an omitted
    field means the same value everywhere.
    """
    for f in fields(cls):
        if f.name == name:
            return f.default
    raise KeyError(f"{cls.__name__} has no field {name!r}")
