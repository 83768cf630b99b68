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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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

    Stays are grouped by node and edge runs by undirected edge, each group in
    time order. A vectorised pass finds the groups where some stay (run) starts
    before an earlier one of the group has ended (plus the clearance); only
    those are swept in Python, comparing a stay (run) with the earlier ones that
    may still overlap it. The cost is about linear in the number of stays plus
    the number of conflicts.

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
    code: dict[str, int] = {}
    names: list[str] = []
    node_of, arrive, depart, agv_of = [], [], [], []
    for a, path in enumerate(paths):
        for s in path:
            k = code.get(s.node)
            if k is None:
                k = code[s.node] = len(names)
                names.append(s.node)
            node_of.append(k)
            arrive.append(s.arrive)
            depart.append(math.inf if s.depart is None else s.depart)
            agv_of.append(a)
    if not node_of:
        return []
    node_arr = np.array(node_of, dtype=np.int64)
    arr = np.array(arrive, dtype=float)
    dep = np.array(depart, dtype=float)
    agv = np.array(agv_of, dtype=np.int64)
    found: list[tuple[float, Conflict]] = []

    def add(kind: str, a: int, b: int, node, edge_a, edge_b, ta, tb) -> None:
        if a > b:
            a, b, ta, tb, edge_a = b, a, tb, ta, edge_b
        times = tuple((float(x), None if y == math.inf else float(y)) for x, y in (ta, tb))
        found.append((max(ta[0], tb[0]), Conflict(kind, (ids[a], ids[b]), node, edge_a, times)))

    # node: a stay meets an earlier one (arrive1 <= arrive) of its node iff arrive < depart1 + c
    order = np.lexsort((dep, arr, node_arr))
    for lo, hi in _overlapping_groups(node_arr[order], arr[order], dep[order] + c):
        sel = order[lo:hi]
        node = names[int(node_arr[sel[0]])]
        active: list[tuple[float, float, int]] = []
        for arrive2, depart2, a in zip(arr[sel].tolist(), dep[sel].tolist(), agv[sel].tolist()):
            active = [st for st in active if arrive2 < st[1] + c]
            for a1, d1, b in active:
                if b != a:
                    add("node", b, a, node, None, None, (a1, d1), (arrive2, depart2))
            active.append((arrive2, depart2, a))
    # edges: the run from stay i to stay i + 1 of one AGV (the next stay is of the same AGV)
    run = np.flatnonzero((agv[:-1] == agv[1:]) & np.isfinite(dep[:-1]))
    if len(run):
        u, v = node_arr[run], node_arr[run + 1]
        edge = np.minimum(u, v) * len(names) + np.maximum(u, v)
        d_run, a_run = dep[run], arr[run + 1]
        order = np.lexsort((a_run, d_run, edge))
        # an earlier run (d1 <= d2) can meet this one only while it is still on the edge (a1 > d2)
        for lo, hi in _overlapping_groups(edge[order], d_run[order], a_run[order]):
            sel = order[lo:hi]
            active_runs: list[tuple[float, float, int, int, int]] = []
            for d2, a2, a, u2, v2 in zip(d_run[sel].tolist(), a_run[sel].tolist(), agv[run[sel]].tolist(),
                                         u[sel].tolist(), v[sel].tolist()):
                active_runs = [r for r in active_runs if r[1] > d2]
                for d1, a1, b, u1, v1 in active_runs:
                    if b == a:
                        continue
                    e1, e2 = (names[u1], names[v1]), (names[u2], names[v2])
                    if u1 != u2:  # opposite directions: the open intervals (d1, a1), (d2, a2) overlap
                        add("head-on", b, a, None, e1, e2, (d1, a1), (d2, a2))
                    elif d1 < d2 and a1 > a2:  # same direction: the one that left first arrives later
                        add("overtaking", b, a, None, e1, e2, (d1, a1), (d2, a2))
                active_runs.append((d2, a2, a, u2, v2))
    found.sort(key=lambda x: (x[0], x[1].kind, x[1].agvs, x[1].node or "", x[1].edge or ("", "")))
    return [f for _, f in found]


def _overlapping_groups(group: np.ndarray, start: np.ndarray, end: np.ndarray) -> list[tuple[int, int]]:
    """``(lo, hi)`` of every group (runs of equal ``group``, each sorted by ``start``) where an entry starts
    before an earlier entry of its group ends (``start < end`` of that one)."""
    n = len(group)
    if n < 2:
        return []
    first = np.ones(n, dtype=bool)
    first[1:] = group[1:] != group[:-1]
    gid = np.cumsum(first) - 1
    # the largest end of the earlier entries of the same group: a prefix maximum of (group, rank of end)
    rank_order = np.argsort(end, kind="stable")
    rank = np.empty(n, dtype=np.int64)
    rank[rank_order] = np.arange(n)
    key = gid * n + rank
    prefix = np.maximum.accumulate(key)
    prev = np.empty(n, dtype=np.int64)
    prev[0] = -1
    prev[1:] = prefix[:-1]
    has = ~first & (prev >= gid * n)
    prior_end = np.where(has, end[rank_order[np.clip(prev - gid * n, 0, n - 1)]], -np.inf)
    hit = has & (start < prior_end)
    starts = np.flatnonzero(first)
    ends = np.append(starts[1:], n)
    groups = np.unique(gid[hit])
    return [(int(starts[g]), int(ends[g])) for g in groups]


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
    lanes: dict[tuple[str, str], tuple[float, ...]] = {}  # lane lengths looked up once per node pair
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
        speed = agv.speed
        for k, (s, nxt) in enumerate(zip(path, path[1:])):
            d, arrive = s.depart, nxt.arrive
            if d is None:
                bad.append(f"{where}[{k}]: depart null before the last stay")
                break
            if d < s.arrive and not _leq(s.arrive, d):
                bad.append(f"{where}[{k}]: depart {d:g} is before arrive {s.arrive:g}")
            pair = (s.node, nxt.node)
            lengths = lanes.get(pair)
            if lengths is None:
                lengths = lanes[pair] = ci.lane_lengths(*pair) if s.node != nxt.node else ()
            if not lengths:
                bad.append(f"{where}[{k + 1}]: no map edge {s.node!r} -> {nxt.node!r}")
                continue
            want = d + lengths[0] / speed
            if abs(arrive - want) > TIME_RTOL * max(1.0, abs(arrive), abs(want)) and not any(
                    _close(arrive, d + length / speed) for length in lengths[1:]):
                bad.append(f"{where}[{k + 1}]: arrive {arrive:g} at {nxt.node!r}, expected {want:g} "
                           f"(depart {d:g} + length {lengths[0]:g} / speed {speed:g})")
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
