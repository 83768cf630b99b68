"""Timed paths and conflicts (conflicts.md sections 2 and 3).

An *execution* of a schedule says where every AGV is at every moment: per AGV
a list of :class:`Stay` objects ``[node, arrive, depart]``, the AGV running the
map edge between two consecutive stays at its own constant speed. This module
holds the data types the executor (:mod:`hybrid_sched.execute`), the evaluator
and the file checks share, the rules of a timed path (:func:`path_problems`)
and the conflict test of every pair of AGVs (:func:`find_conflicts`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

TIME_RTOL = 1e-9
"""Relative tolerance of the timing equalities of a timed path (conflicts.md section 2)."""


@dataclass(frozen=True)
class Stay:
    """One entry of a timed path: the AGV is at ``node`` from ``arrive`` to ``depart``.

    ``depart`` None: the AGV parks there for ever (the last stay only).
    """

    node: str
    arrive: float
    depart: float | None

    def to_list(self) -> list:
        return [self.node, self.arrive, self.depart]


@dataclass(frozen=True)
class TaskTimes:
    """The executed times of one task (problem.md section 5, read against the timed path)."""

    pickup_start: float
    pickup_end: float
    delivery_start: float
    completion: float


@dataclass(frozen=True)
class Conflict:
    """Two AGVs that collide (conflicts.md section 3).

    Attributes
    ----------
    kind
        ``"node"``, ``"head-on"`` or ``"overtaking"``.
    agvs
        The two AGV ids, in instance order.
    node
        The node of a ``"node"`` conflict (None otherwise).
    edge
        ``(u, v)`` as run by the first AGV, for ``"head-on"`` and ``"overtaking"`` (None otherwise).
    times
        Each AGV's interval, in the order of ``agvs``: the stay ``(arrive, depart)`` for a node
        conflict (depart None: parked), the run ``(depart u, arrive v)`` for an edge conflict.
    """

    kind: str
    agvs: tuple[str, str]
    node: str | None
    edge: tuple[str, str] | None
    times: tuple[tuple[float, float | None], tuple[float, float | None]]

    def describe(self) -> str:
        """One line: kind, both AGVs, the place and the times."""
        place = f"node {self.node}" if self.node is not None else f"edge {self.edge[0]}->{self.edge[1]}"
        (a1, d1), (a2, d2) = self.times
        return (f"{self.kind} conflict of {self.agvs[0]} [{_t(a1)}, {_t(d1)}] and {self.agvs[1]} "
                f"[{_t(a2)}, {_t(d2)}] at {place}")


def _t(x: float | None) -> str:
    return "inf" if x is None else f"{x:g}"


@dataclass
class Execution:
    """An executed schedule: timed paths, executed task times, what stayed unresolved.

    Attributes
    ----------
    paths
        Per AGV (instance order), its timed path.
    task_times
        Task index -> executed times (served tasks only).
    unresolved
        The conflicts of ``paths`` (``[]`` when collision-free).
    stats
        Executor figures (``runtime_s``, ``replans``, ``fallbacks`` ...).
    """

    paths: list[list[Stay]]
    task_times: dict[int, TaskTimes]
    unresolved: list[Conflict] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)


def _end(depart: float | None) -> float:
    return math.inf if depart is None else depart


# -- section 3: conflicts -------------------------------------------------------------


def find_conflicts(ci, paths: Sequence[Sequence[Stay]]) -> list[Conflict]:
    """Every conflict of conflicts.md section 3 between two different AGVs.

    Stays are grouped by node and edge runs by undirected edge; each group is
    swept in time order, comparing a stay (run) only with the earlier ones of
    other AGVs that may still overlap it, so the cost is about linear in the
    number of stays plus the number of conflicts.

    Parameters
    ----------
    ci
        The compiled instance (its ``constraints.clearance`` and AGV ids are read).
    paths
        Per AGV (instance order), its timed path.

    Returns
    -------
    list[Conflict]
        Sorted by the start of the conflict's later interval, then kind, AGVs and place.
    """
    inst = ci.instance
    c = float(inst.constraints.clearance)
    ids = [a.id for a in inst.agvs]
    at: dict[str, list[tuple[float, float, int]]] = defaultdict(list)
    runs: dict[tuple[str, str], list[tuple[float, float, int, str, str]]] = defaultdict(list)
    for a, path in enumerate(paths):
        for k, s in enumerate(path):
            at[s.node].append((float(s.arrive), _end(s.depart), a))
            if k + 1 < len(path) and s.depart is not None:
                nxt = path[k + 1]
                key = (s.node, nxt.node) if s.node <= nxt.node else (nxt.node, s.node)
                runs[key].append((float(s.depart), float(nxt.arrive), a, s.node, nxt.node))
    found: list[tuple[float, Conflict]] = []

    def add(kind: str, a: int, b: int, node, edge_a, edge_b, ta, tb) -> None:
        if a > b:
            a, b, ta, tb, edge_a = b, a, tb, ta, edge_b
        times = tuple((float(x), None if y == math.inf else float(y)) for x, y in (ta, tb))
        found.append((max(ta[0], tb[0]), Conflict(kind, (ids[a], ids[b]), node, edge_a, times)))

    for node, stays in at.items():
        stays.sort()
        active: list[tuple[float, float, int]] = []
        for arrive, depart, a in stays:
            # an earlier stay (arrive1 <= arrive) conflicts iff arrive < depart1 + c
            active = [s for s in active if arrive < s[1] + c]
            for a1, d1, b in active:
                if b != a:
                    add("node", b, a, node, None, None, (a1, d1), (arrive, depart))
            active.append((arrive, depart, a))
    for edge_runs in runs.values():
        edge_runs.sort()
        active_runs: list[tuple[float, float, int, str, str]] = []
        for d2, a2, a, u2, v2 in edge_runs:
            # an earlier run (d1 <= d2) can meet this one only while it is still on the edge (a1 > d2)
            active_runs = [r for r in active_runs if r[1] > d2]
            for d1, a1, b, u1, v1 in active_runs:
                if b == a:
                    continue
                if u1 != u2:  # opposite directions: the open intervals (d1, a1), (d2, a2) overlap
                    add("head-on", b, a, None, (u1, v1), (u2, v2), (d1, a1), (d2, a2))
                elif d1 < d2 and a1 > a2:  # same direction: the one that left first arrives later
                    add("overtaking", b, a, None, (u1, v1), (u2, v2), (d1, a1), (d2, a2))
            active_runs.append((d2, a2, a, u2, v2))
    found.sort(key=lambda x: (x[0], x[1].kind, x[1].agvs, x[1].node or "", x[1].edge or ("", "")))
    return [f for _, f in found]


# -- section 2: the rules of a timed path ------------------------------------------------


def _close(x: float, y: float) -> bool:
    return abs(x - y) <= TIME_RTOL * max(1.0, abs(x), abs(y))


def _leq(x: float, y: float) -> bool:
    return x <= y + TIME_RTOL * max(1.0, abs(x), abs(y))


def path_problems(ci, routes: Sequence[Sequence[int]], execution: Execution) -> list[str]:
    """Every broken rule of conflicts.md section 2, one message each naming the AGV, stay or task.

    Parameters
    ----------
    ci
        The compiled instance (a graph or grid map).
    routes
        ``routes[a]``: task indices of AGV ``a`` in service order.
    execution
        The timed paths and executed task times to check.

    Returns
    -------
    list[str]
        ``[]`` when every timed path and every task time keeps the rules.
    """
    return [msg for _, msg in path_problems_by_agv(ci, routes, execution)]


def path_problems_by_agv(ci, routes: Sequence[Sequence[int]], execution: Execution) -> list[tuple[int | None, str]]:
    """:func:`path_problems` with the index of the AGV each message is about (None: the whole execution)."""
    inst = ci.instance
    problems: list[tuple[int | None, str]] = []
    if len(execution.paths) != len(inst.agvs):
        return [(None, f"timed paths: {len(execution.paths)} given, expected one per AGV ({len(inst.agvs)})")]
    for a, (agv, path, route) in enumerate(zip(inst.agvs, execution.paths, routes)):
        where = f"routes[{a}] ({agv.id}).timed_path"
        bad: list[str] = []  # this AGV's messages
        if not path:
            problems.append((a, f"{where}: is empty; it must start with a stay at {agv.start!r}"))
            continue
        first = path[0]
        if first.node != agv.start or first.arrive != 0:
            bad.append(f"{where}[0]: [{first.node!r}, {first.arrive:g}, ...] must be at start {agv.start!r} "
                       "with arrive 0")
        if first.depart is not None and not _leq(agv.available_at, first.depart):
            bad.append(f"{where}[0]: depart {first.depart:g} is before available_at {agv.available_at:g}")
        for k, (s, nxt) in enumerate(zip(path, path[1:])):
            if s.depart is None:
                bad.append(f"{where}[{k}]: depart null before the last stay")
                break
            if not _leq(s.arrive, s.depart):
                bad.append(f"{where}[{k}]: depart {s.depart:g} is before arrive {s.arrive:g}")
            lengths = ci.lane_lengths(s.node, nxt.node) if s.node != nxt.node else ()
            if not lengths:
                bad.append(f"{where}[{k + 1}]: no map edge {s.node!r} -> {nxt.node!r}")
                continue
            want = [s.depart + length / agv.speed for length in lengths]
            if not any(_close(nxt.arrive, w) for w in want):
                bad.append(f"{where}[{k + 1}]: arrive {nxt.arrive:g} at {nxt.node!r}, expected {want[0]:g} "
                           f"(depart {s.depart:g} + length {lengths[0]:g} / speed {agv.speed:g})")
        last = path[-1]
        if last.depart is not None:
            bad.append(f"{where}[{len(path) - 1}]: the last stay must have depart null (parked)")
        if inst.constraints.return_to_start and last.node != agv.start:
            bad.append(f"{where}[{len(path) - 1}]: parks at {last.node!r}; return_to_start asks for {agv.start!r}")
        bad += _task_problems(ci, a, path, route, execution.task_times)
        problems += [(a, msg) for msg in bad]
    return problems


def _task_problems(ci, a: int, path: Sequence[Stay], route: Sequence[int], times: dict) -> list[str]:
    """Task times against the stays: inside a stay at the right node, in route order, no overlap."""
    inst = ci.instance
    agv = inst.agvs[a]
    out: list[str] = []
    k = 0  # index of the stay where the previous task ended
    prev_end = -math.inf
    for j in route:
        task = inst.tasks[j]
        where = f"routes[{a}] ({agv.id}): task {task.id!r}"
        tt = times.get(j)
        if tt is None:
            out.append(f"{where}: no executed times")
            continue
        if not _leq(task.release, tt.pickup_start):
            out.append(f"{where}: pickup_start {tt.pickup_start:g} is before release {task.release:g}")
        if not _close(tt.pickup_end, tt.pickup_start + task.pickup_service):
            out.append(f"{where}: pickup_end {tt.pickup_end:g} != pickup_start + pickup_service "
                       f"{tt.pickup_start + task.pickup_service:g}")
        if not _close(tt.completion, tt.delivery_start + task.delivery_service):
            out.append(f"{where}: completion {tt.completion:g} != delivery_start + delivery_service "
                       f"{tt.delivery_start + task.delivery_service:g}")
        if not _leq(prev_end, tt.pickup_start):
            out.append(f"{where}: pickup_start {tt.pickup_start:g} is before the previous task's completion "
                       f"{prev_end:g}")
        if not _leq(tt.pickup_end, tt.delivery_start):
            out.append(f"{where}: delivery_start {tt.delivery_start:g} is before pickup_end {tt.pickup_end:g}")
        kp = _stay_holding(path, k, task.pickup, tt.pickup_start, tt.pickup_end)
        if kp is None:
            out.append(f"{where}: [pickup_start, pickup_end] = [{tt.pickup_start:g}, {tt.pickup_end:g}] lies in "
                       f"no stay at pickup {task.pickup!r} (from stay {k} on)")
            kp = k
        kd = _stay_holding(path, kp, task.delivery, tt.delivery_start, tt.completion)
        if kd is None:
            out.append(f"{where}: [delivery_start, completion] = [{tt.delivery_start:g}, {tt.completion:g}] lies "
                       f"in no stay at delivery {task.delivery!r} (from stay {kp} on)")
            kd = kp
        k = kd
        prev_end = max(prev_end, tt.completion)
    return out


def _stay_holding(path: Sequence[Stay], k: int, node: str, start: float, end: float) -> int | None:
    """Index (>= k) of the stay at ``node`` that holds ``[start, end]``, None when there is none."""
    while k < len(path) and path[k].depart is not None and not _leq(end, path[k].depart):
        k += 1  # this stay ends before the interval does
    while k < len(path) and _leq(path[k].arrive, start):
        s = path[k]
        if s.node == node and (s.depart is None or _leq(end, s.depart)):
            return k
        k += 1  # a stay of no length (passing through) may precede the right one
    return None
