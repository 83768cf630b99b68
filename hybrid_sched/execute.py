"""The executor: from task orders to collision-free timed paths (conflicts.md).

Prioritised planning (Erdmann and Lozano-Perez 1987; Silver 2005) with
safe-interval path planning (:mod:`hybrid_sched.sipp`) over a reservation
table (:mod:`hybrid_sched.reservations`):

1. Every AGV gets its sequence of goals from its task order: pickup (wait for
   the release, stay the pickup service), delivery (stay the delivery
   service), ..., and a parking node: its start with ``return_to_start``,
   else the first node *out of the way* it can hold for ever: no task's
   pickup or delivery, no AGV's start, no neighbour of a parked AGV, and one
   whose neighbours stay joined without it (the AGV blocks no aisle), and no
   goal of an AGV planned after it; where none is left (a small map), the
   first node it can hold for ever.
2. Priorities come from the schedule: the AGV whose earliest (conflict-free)
   finishing time is latest is planned first, so the critical AGV keeps its
   timing; AGVs without tasks last. Until it is planned, an AGV holds its start
   from 0 to its ``available_at``.
3. The AGVs are planned one at a time, each against the stays and edge runs of
   the ones before it (a parked AGV holds its node to +inf). Its whole goal
   sequence is one search, so it never commits to an arrival with no way on.
4. Deadlock-safe fallback: when an AGV finds no path, it is re-prioritised
   (moved to half its position in the order, the AGVs it jumps over are
   planned again after it); a first AGV always finds a path, so this ends.
   When the deadline passes, or after too many re-prioritisations, the AGVs
   not planned yet get their conflict-free-timetable paths (ignoring the
   others) and the conflicts that remain are reported in
   :attr:`~hybrid_sched.timed.Execution.unresolved`, never hidden.

The result passes :func:`hybrid_sched.timed.find_conflicts` with no conflict
whenever ``unresolved`` is empty (the tests hold this on random grid and graph
instances with every clearance).
"""

from __future__ import annotations

import heapq
import logging
import math
import random
import time
import weakref
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.reservations import INF, Reservations
from hybrid_sched.sipp import Goal, Plan, PlanTimeout, plan_goals
from hybrid_sched.timed import Execution, Stay, TaskTimes, find_conflicts

log = logging.getLogger(__name__)

MAX_REPRIORITISE_PER_AGV = 4
"""Re-prioritisations allowed per AGV (on average) in one pass over the fleet."""
EXPANSIONS_PER_GOAL = 50
"""Search states allowed per goal and per node across the map before a search counts as failed."""
RANDOM_RESTARTS = 8
"""Passes from a random order tried when the first pass leaves AGVs unplanned (deadline permitting)."""


@dataclass(eq=False)
class _MapData:
    """The map as the search reads it: neighbour lists, node coordinates, distance rows."""

    neighbours: list[list[tuple[int, float]]]
    undirected: list[set[int]]
    grid_width: int  # 0 on graph maps
    node_id: object
    index: object
    csr_t: object = None  # graphs: the reversed adjacency, for distances to a goal
    rows: dict[int, list[float]] = field(default_factory=dict)
    parking: tuple[list[bool], list[float]] | None = None  # see _parking_field

    def distances_to(self, goals: Sequence[int]) -> None:
        """Make the exact distance rows to ``goals`` (graph maps; one batched Dijkstra)."""
        from scipy.sparse.csgraph import dijkstra

        todo = [g for g in dict.fromkeys(goals) if g not in self.rows]
        if todo:
            d = np.atleast_2d(dijkstra(self.csr_t, directed=True, indices=todo))
            for g, row in zip(todo, d):
                self.rows[g] = row.tolist()


_MAPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _map_data(ci: CompiledInstance) -> _MapData:
    data = _MAPS.get(ci)
    if data is not None:
        return data
    g = ci.map_graph
    if g is None:
        raise ValueError("the executor needs a graph or grid map (constraints.conflicts 'avoid')")
    csr = g.csr.tocsr()
    indptr, indices, lengths = csr.indptr.tolist(), csr.indices.tolist(), csr.data.tolist()
    n = g.num_nodes
    neighbours = [list(zip(indices[indptr[u]:indptr[u + 1]], lengths[indptr[u]:indptr[u + 1]])) for u in range(n)]
    undirected = [set(indices[indptr[u]:indptr[u + 1]]) for u in range(n)]
    for u in range(n):
        for v in indices[indptr[u]:indptr[u + 1]]:
            undirected[v].add(u)
    grid_width = g.width if g.free is not None else 0
    data = _MapData(neighbours, undirected, grid_width, g.node_id, g.index,
                    None if grid_width else csr.T.tocsr())
    _MAPS[ci] = data
    return data


# -- parking --------------------------------------------------------------------------------


def _bypassable(md: _MapData, v: int) -> bool:
    """Whether the neighbours of ``v`` stay joined, within two steps, when ``v`` is blocked."""
    nb = md.undirected[v]
    if len(nb) <= 1:
        return True
    near = set(nb)
    for w in nb:
        near |= md.undirected[w]
    near.discard(v)
    first = next(iter(nb))
    seen = {first}
    todo = [first]
    while todo:
        x = todo.pop()
        for y in md.undirected[x]:
            if y in near and y not in seen:
                seen.add(y)
                todo.append(y)
    return nb <= seen


def _parking_field(ci: CompiledInstance, md: _MapData) -> tuple[list[bool], list[float]]:
    """Nodes out of the way (no task node, no start, bypassable) and every node's distance to the nearest one.

    When the map has no such node, every node qualifies (a small map: each AGV parks at the first
    node it can hold for ever, and the re-prioritisation sorts out who parks where).
    """
    if md.parking is not None:
        return md.parking
    inst = ci.instance
    n = len(md.neighbours)
    used = {md.index(a.start) for a in inst.agvs}
    used |= {md.index(t.pickup) for t in inst.tasks} | {md.index(t.delivery) for t in inst.tasks}
    reach = [bool(md.neighbours[v]) or v in used for v in range(n)]
    ok = [reach[v] and v not in used and _bypassable(md, v) for v in range(n)]
    if not any(ok):  # a node off the tasks that is no bypass may be the one way through: rather any node that
        ok = reach   # no AGV planned later needs (see _plan_in_order)
    dist = [INF] * n  # multi-source Dijkstra along reversed edges: distance to the nearest parking node
    heap = [(0.0, v) for v in range(n) if ok[v]]
    for _, v in heap:
        dist[v] = 0.0
    reverse: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for u in range(n):
        for v, length in md.neighbours[u]:
            reverse[v].append((u, length))
    while heap:
        d, v = heapq.heappop(heap)
        if d > dist[v]:
            continue
        for u, length in reverse[v]:
            if d + length < dist[u]:
                dist[u] = d + length
                heapq.heappush(heap, (d + length, u))
    md.parking = (ok, dist)
    return md.parking


# -- goals and heuristics -------------------------------------------------------------------


def _goals(ci: CompiledInstance, md: _MapData, route: Sequence[int], park: int) -> list[Goal]:
    """Pickup, delivery, ... and the parking goal (``park`` -1: any node out of the way)."""
    inst = ci.instance
    goals: list[Goal] = []
    for j in route:
        t = inst.tasks[j]
        goals.append(Goal(md.index(t.pickup), float(t.release), float(t.pickup_service)))
        goals.append(Goal(md.index(t.delivery), 0.0, float(t.delivery_service)))
    goals.append(Goal(park, 0.0, 0.0))
    return goals


def _heuristic(md: _MapData, goals: Sequence[Goal], speed: float, park_dist: list[float]):
    """``h(g, v)``: a lower bound of the time from node ``v`` to goal ``g`` (consistent)."""
    nodes = [x.node for x in goals]
    last = len(goals) - 1
    inv = 1.0 / speed
    w = md.grid_width
    if nodes[last] < 0:
        nodes = nodes[:last]
    if w:
        gr = [x // w for x in nodes]
        gc = [x % w for x in nodes]
        if len(nodes) == last:

            def h_park(g: int, v: int) -> float:
                if g == last:
                    return park_dist[v] * inv
                return (abs(v // w - gr[g]) + abs(v % w - gc[g])) * inv
            return h_park

        def h(g: int, v: int) -> float:
            return (abs(v // w - gr[g]) + abs(v % w - gc[g])) * inv
        return h
    md.distances_to(nodes)
    rows = [md.rows[x] for x in nodes]
    if len(nodes) == last:
        rows.append(park_dist)

    def h_graph(g: int, v: int) -> float:
        return rows[g][v] * inv
    return h_graph


# -- prioritised planning ------------------------------------------------------------------


@dataclass(frozen=True)
class _Fleet:
    """What planning one AGV needs, per AGV (instance order)."""

    md: _MapData
    starts: list[int]
    avail: list[float]
    speed: list[float]
    goals: list[list[Goal]]
    heur: list
    eligible: list[bool]
    clearance: float
    width: int  # about the number of nodes across the map (square root of its size)


@dataclass
class _Attempt:
    plans: dict[int, Plan]
    order: list[int]
    moved: int
    expansions: int
    timed_out: bool


def _anywhere(v: int) -> bool:
    return True


def _plan_in_order(fleet: _Fleet, order: list[int], deadline: float | None,
                   table: Reservations | None = None) -> _Attempt:
    """Plan the AGVs one at a time in ``order``; a failed AGV moves to half its position (back-off).

    With ``table`` (the paths of the AGVs not in ``order``) they are planned against it and the
    first failure ends the attempt (no back-off: the others are not planned again).
    """
    md = fleet.md
    starts, avail = fleet.starts, fleet.avail
    m = len(order)
    backoff = table is None
    if table is None:
        table = Reservations(fleet.clearance, len(md.neighbours))
    free_from = table.free_from
    undirected = md.undirected
    eligible = fleet.eligible

    pending: Counter = Counter()  # goal nodes of the AGVs not planned yet: no parking there
    for a in order:
        pending.update(g.node for g in fleet.goals[a][:-1])

    def parkable(v: int) -> bool:  # out of the way, and no AGV parked next to it (no walls of parked AGVs)
        if not eligible[v] or pending[v] > 0:
            return False
        for w in undirected[v]:
            ff = free_from.get(w)
            if ff and ff[-1] == INF:
                return False
        return True

    for a in order:
        table.add_stay(starts[a], 0.0, avail[a], a)  # held until it is planned
    plans: dict[int, Plan] = {}
    expansions = moved = pos = 0
    timed_out = False
    while pos < m:
        a = order[pos]
        table.remove_stay(starts[a], 0.0, a)
        pending.subtract(g.node for g in fleet.goals[a][:-1])
        # a search that fails may visit every state; past the cap it counts as failed (the back-off follows),
        # except first in the order, where nothing else could help
        cap = None if backoff and pos == 0 else EXPANSIONS_PER_GOAL * len(fleet.goals[a]) * fleet.width
        try:
            p = plan_goals(md.neighbours, table, starts[a], avail[a], fleet.speed[a], fleet.goals[a], fleet.heur[a],
                           deadline=deadline, parkable=parkable, max_expansions=cap)
            if p is None and fleet.goals[a][-1].node < 0:  # no node out of the way to hold: park where it can
                p = plan_goals(md.neighbours, table, starts[a], avail[a], fleet.speed[a], fleet.goals[a],
                               fleet.heur[a], deadline=deadline, parkable=_anywhere, max_expansions=cap)
        except PlanTimeout:
            timed_out = True
            break
        if p is not None:
            expansions += p.expansions
            plans[a] = p
            table.add_path(p.nodes, p.arrive, p.depart, a)
            pos += 1
            continue
        table.add_stay(starts[a], 0.0, avail[a], a)
        pending.update(g.node for g in fleet.goals[a][:-1])
        if not backoff or pos == 0 or moved >= MAX_REPRIORITISE_PER_AGV * m:
            break
        moved += 1
        q = pos // 2
        for b in order[q:pos]:  # plan these again after ``a``
            pb = plans.pop(b)
            table.remove_path(pb.nodes, pb.arrive, pb.depart, b)
            table.add_stay(starts[b], 0.0, avail[b], b)
            pending.update(g.node for g in fleet.goals[b][:-1])
        order = order[:q] + [a] + order[q:pos] + order[pos + 1:]
        pos = q
    return _Attempt(plans, order, moved, expansions, timed_out)


def _make_fleet(ci: CompiledInstance, md: _MapData, plan_routes, agvs) -> _Fleet:
    """Goals and heuristics of the AGVs ``agvs`` (None for the others)."""
    inst = ci.instance
    m = len(inst.agvs)
    starts = [md.index(a.start) for a in inst.agvs]
    back = inst.constraints.return_to_start
    speed = [float(a.speed) for a in inst.agvs]
    avail = [float(a.available_at) for a in inst.agvs]
    eligible, park_dist = _parking_field(ci, md)
    goals: list = [None] * m
    heur: list = [None] * m
    for a in agvs:
        goals[a] = _goals(ci, md, plan_routes[a], starts[a] if back else -1)
        heur[a] = _heuristic(md, goals[a], speed[a], park_dist)
    width = math.isqrt(max(1, len(md.neighbours))) + 1
    return _Fleet(md, starts, avail, speed, goals, heur, eligible, float(inst.constraints.clearance), width)


def _stays(md: _MapData, p: Plan) -> list[Stay]:
    return [Stay(md.node_id(v), float(ar), None if de == INF else float(de)) for v, ar, de in zip(p.nodes, p.arrive,
                                                                                                   p.depart)]


def _task_times(p: Plan, route: Sequence[int]) -> dict[int, TaskTimes]:
    out = {}
    for i, j in enumerate(route):
        (ps, pe), (ds, cp) = p.served[2 * i], p.served[2 * i + 1]
        out[j] = TaskTimes(float(ps), float(pe), float(ds), float(cp))
    return out


# -- the executor ---------------------------------------------------------------------------


def execute(ci: CompiledInstance, routes: Sequence[Sequence[int]], *, deadline: float | None = None,
            seed: int = 0) -> Execution:
    """Collision-free timed paths for the task orders ``routes`` (conflicts.md sections 2 and 3).

    Parameters
    ----------
    ci
        The compiled instance; its map must be a graph or a grid.
    routes
        ``routes[a]``: task indices of AGV ``a`` in service order.
    deadline
        A ``time.monotonic()`` value: when it passes, the AGVs not planned yet get
        paths that ignore the others and their conflicts are reported.
    seed
        Breaks ties between AGVs of equal priority.

    Returns
    -------
    Execution
        Timed paths per AGV (instance order), executed task times, the conflicts that
        remain (``[]`` when collision-free) and ``stats``: ``runtime_s``,
        ``reprioritised`` (AGVs moved up after a failed search), ``fallbacks`` (AGVs
        whose path ignores the others), ``expansions`` (search states), ``timed_out``.
    """
    from hybrid_sched.evaluator import evaluate

    t0 = time.monotonic()
    inst = ci.instance
    md = _map_data(ci)
    ideal = evaluate(ci, routes)
    plan_routes = ideal.routes
    m = len(inst.agvs)
    fleet = _make_fleet(ci, md, plan_routes, range(m))
    starts, avail, speed, goals, heur, eligible = (fleet.starts, fleet.avail, fleet.speed, fleet.goals, fleet.heur,
                                                   fleet.eligible)

    rng = random.Random(seed)
    ties = [rng.random() for _ in range(m)]
    busy = sorted((a for a in range(m) if plan_routes[a]), key=lambda a: (-float(ideal.agv_finish[a]), ties[a], a))
    order = busy + [a for a in range(m) if not plan_routes[a]]

    attempt = _plan_in_order(fleet, order, deadline)
    moved, expansions, timed_out = attempt.moved, attempt.expansions, attempt.timed_out
    restarts = 0
    while len(attempt.plans) < m and not timed_out and restarts < RANDOM_RESTARTS:
        restarts += 1  # a fresh start from a random order: the back-off only moves one AGV at a time
        shuffled = order[:]
        rng.shuffle(shuffled)
        again = _plan_in_order(fleet, shuffled, deadline)
        moved += again.moved
        expansions += again.expansions
        timed_out = again.timed_out
        if len(again.plans) > len(attempt.plans):
            attempt = again
    plans, order = attempt.plans, attempt.order
    fallbacks = [a for a in order if a not in plans]
    empty = Reservations(fleet.clearance, len(md.neighbours))
    for a in fallbacks:  # a path that keeps every rule of section 2 but ignores the other AGVs
        p = plan_goals(md.neighbours, empty, starts[a], avail[a], speed[a], goals[a], heur[a],
                       parkable=eligible.__getitem__)
        if p is None:  # cannot happen on a validated instance (every goal is reachable)
            raise RuntimeError(f"executor: no path at all for AGV {inst.agvs[a].id!r}")
        expansions += p.expansions
        plans[a] = p
    paths: list[list[Stay]] = []
    task_times: dict[int, TaskTimes] = {}
    for a in range(m):
        paths.append(_stays(md, plans[a]))
        task_times.update(_task_times(plans[a], plan_routes[a]))
    unresolved = find_conflicts(ci, paths) if fallbacks else []
    stats = {
        "runtime_s": time.monotonic() - t0,
        "reprioritised": moved,
        "restarts": restarts,
        "fallbacks": len(fallbacks),
        "expansions": expansions,
        "timed_out": timed_out,
    }
    if fallbacks:
        log.info("executor: %d AGVs planned without the others (%d conflicts)", len(fallbacks), len(unresolved))
    return Execution(paths, task_times, unresolved, stats)


def replan(ci: CompiledInstance, routes: Sequence[Sequence[int]], base: Execution, agvs: Sequence[int], *,
           deadline: float | None = None) -> Execution | None:
    """The execution of ``routes`` where only the AGVs ``agvs`` differ from ``base``'s orders.

    The other AGVs keep their timed paths (still collision-free among themselves: dropping
    paths frees the map), and the AGVs ``agvs`` are planned after them, in the order given.
    A cheap candidate score for a search over orders (:mod:`solvers.executed`); a full
    :func:`execute` may give a better execution of the same orders.

    Returns
    -------
    Execution or None
        None when ``base`` has unresolved conflicts, or one of ``agvs`` finds no path.
    """
    from hybrid_sched.evaluator import evaluate

    if base.unresolved:
        return None
    t0 = time.monotonic()
    md = _map_data(ci)
    plan_routes = evaluate(ci, routes).routes
    changed = list(dict.fromkeys(int(a) for a in agvs))
    fleet = _make_fleet(ci, md, plan_routes, changed)
    table = Reservations(fleet.clearance, len(md.neighbours))
    keep = set(range(len(plan_routes))) - set(changed)
    for a in keep:
        path = base.paths[a]
        table.add_path([md.index(s.node) for s in path], [s.arrive for s in path],
                       [INF if s.depart is None else s.depart for s in path], a)
    attempt = _plan_in_order(fleet, changed, deadline, table=table)
    if len(attempt.plans) < len(changed):
        return None
    paths = list(base.paths)
    task_times = {j: base.task_times[j] for a in keep for j in plan_routes[a]}
    for a in changed:
        paths[a] = _stays(md, attempt.plans[a])
        task_times.update(_task_times(attempt.plans[a], plan_routes[a]))
    stats = {"runtime_s": time.monotonic() - t0, "replanned": len(changed), "expansions": attempt.expansions}
    return Execution(paths, task_times, [], stats)
