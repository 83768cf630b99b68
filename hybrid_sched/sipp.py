"""Safe-interval path planning (SIPP) of one AGV through a sequence of goals.

Phillips and Likhachev (ICRA 2011): a search state is a node and one of its
*safe intervals* (a stretch of time in which no reserved stay forbids being
there); the earliest arrival in a safe interval dominates every later one,
because waiting at a node is free. Time is continuous, an edge ``u -> v``
takes ``length / speed`` and the AGV never stops on it.

The search runs over all goals of one AGV at once (a *multi-label* search,
as in MAPF with task sequences): a state also holds the index of the next
goal, and at that goal's node the AGV serves it (waits for the release, then
stays the service time, all inside the one safe interval). Planning the
goals together means an early arrival at a goal that leaves no way out is
never committed to. The last goal is the parking node, which needs a safe
interval that never ends.

The states are ordered by their goal index first (the furthest along first),
then by ``t + h`` with ``h`` a lower bound of the time to the current goal
(Manhattan on grids, exact reverse-Dijkstra distances on graphs). So the
search is A* towards one goal at a time and takes the earliest service of
every goal in turn (earlier task completions are what the objective prices),
and it backtracks to a later arrival at a goal only when no way on exists from
the earlier one: each service is as early as it can be given the ones before.
"""

from __future__ import annotations

import heapq
import math
import time
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from hybrid_sched.reservations import INF, Reservations

DEADLINE_CHECK_EVERY = 1024
"""Popped states between two looks at the clock."""


class PlanTimeout(Exception):
    """The deadline passed during a search."""


@dataclass(frozen=True)
class Goal:
    """One stop of an AGV: be at ``node``, start no earlier than ``release``, stay ``service``."""

    node: int
    release: float
    service: float


@dataclass
class Plan:
    """A timed path in index form and the service times of every goal.

    ``nodes[k]`` is held over ``[arrive[k], depart[k]]`` (``depart[-1]`` inf);
    ``served[g] = (start, end)`` of goal ``g`` (the parking goal included).
    """

    nodes: list[int]
    arrive: list[float]
    depart: list[float]
    served: list[tuple[float, float]]
    expansions: int


def plan_goals(
    neighbours: Sequence[Sequence[tuple[int, float]]],
    table: Reservations,
    start: int,
    available_at: float,
    speed: float,
    goals: Sequence[Goal],
    heuristic: Callable[[int, int], float],
    *,
    deadline: float | None = None,
    max_expansions: int | None = None,
    parkable: Callable[[int], bool] | None = None,
) -> Plan | None:
    """Earliest-arrival SIPP of one AGV from ``start`` through ``goals`` (the last one: park for ever).

    Parameters
    ----------
    neighbours
        ``neighbours[u]``: ``(v, length)`` of every edge ``u -> v``.
    table
        The reservations of the AGVs planned before (not changed here).
    start, available_at, speed
        Where the AGV stands at time 0, when it may leave, its speed.
    goals
        The stops in order; the last is the parking node (release and service 0).
    heuristic
        ``heuristic(g, v)``: a lower bound of the time from node ``v`` to goal ``g``
        (consistent, so that the first arrival taken at a goal is its earliest).
    deadline
        A ``time.monotonic()`` value; past it :class:`PlanTimeout` is raised.
    max_expansions
        Stop (return None) after this many states.
    parkable
        With a last goal of node -1: where the AGV may park (it takes the first such node
        it can hold for ever).

    Returns
    -------
    Plan or None
        None when no collision-free path exists against ``table`` (or the cap was hit).
    """
    if deadline is not None and time.monotonic() > deadline:
        raise PlanTimeout
    first = table.interval_at(start, 0.0)
    if first is None or first[2] < available_at:
        return None
    last = len(goals) - 1
    g_node = [g.node for g in goals]
    g_rel = [g.release for g in goals]
    g_srv = [g.service for g in goals]
    free_from, free_until = table.free_from, table.free_until
    run_dep = table.run_departures
    num_nodes = table.num_nodes
    span = table.longest_run * (1.0 + 1e-9) + 1e-9  # no run lasts longer (slack for float noise)
    earliest_departure = table.earliest_departure
    nextafter = math.nextafter
    push, pop = heapq.heappush, heapq.heappop
    # records[i] = (parent, node, t, depart_parent, goal_served); goal_served -1 for a move
    records: list[tuple[int, int, float, float, int]] = [(-1, start, available_at, 0.0, -1)]
    best: dict[tuple[int, int, int], float] = {(0, start, first[0]): available_at}
    # the earliest service start at each goal that the goal's safe intervals allow (a lower bound that
    # sees a goal held by others: the search does not flood the region around a goal that is busy)
    fits = [_service_fits(table, gl, gi == last) for gi, gl in enumerate(goals)]

    def f_of(g: int, x: float) -> float:
        fit = fits[g]
        if fit is None:
            return x
        thr, starts, rel = fit
        y = x if x > rel else rel
        i = bisect_left(thr, y)
        if i == len(thr):
            return INF
        s0 = starts[i]
        return y if y > s0 else s0

    h0 = heuristic(0, start)
    heap = [(0, f_of(0, available_at + h0), h0, available_at, 0, 0, start, first[0], first[2])]
    expansions = 0
    while heap:
        _, _, _, t, rec, g, u, k, end = pop(heap)
        key = (g, u, k)
        if best.get(key, INF) < t:
            continue
        expansions += 1
        if expansions % DEADLINE_CHECK_EVERY == 0:
            if deadline is not None and time.monotonic() > deadline:
                raise PlanTimeout
            if max_expansions is not None and expansions > max_expansions:
                return None
        if g == last:
            if end == INF and (u == g_node[g] or (g_node[g] < 0 and parkable(u))):
                return _reconstruct(records, rec, last + 1, expansions)
        elif u == g_node[g]:
            ts = t if t > g_rel[g] else g_rel[g]
            te = ts + g_srv[g]
            if te <= end:  # serve here and now: the earliest service, nothing else can beat it
                nkey = (g + 1, u, k)
                if te < best.get(nkey, INF):
                    best[nkey] = te
                    records.append((rec, u, te, ts, g))
                    hd = heuristic(g + 1, u)
                    push(heap, (-g - 1, f_of(g + 1, te + hd), hd, te, len(records) - 1, g + 1, u, k, end))
                continue
        for v, length in neighbours[u]:
            tau = length / speed
            until = free_until.get(v)
            ekey = u * num_nodes + v if u < v else v * num_nodes + u
            runs = run_dep.get(ekey)
            if runs:  # runs that leave before the latest arrival and may still be on the edge at the first departure
                i = bisect_right(runs, t - span)
                if i == len(runs) or runs[i] >= end + tau:
                    runs = None
            if not until:  # nobody was ever here: one safe interval
                td = earliest_departure(u, v, t, end, tau) if runs else t
                if td is None:
                    continue
                ta = td + tau
                nkey = (g, v, 0)
                if ta < best.get(nkey, INF):
                    best[nkey] = ta
                    records.append((rec, v, ta, td, -1))
                    hd = heuristic(g, v)
                    push(heap, (-g, f_of(g, ta + hd), hd, ta, len(records) - 1, g, v, 0, INF))
                continue
            after = free_from[v]
            n = len(until)
            lo_arr = t + tau
            hi_arr = end + tau
            kv = bisect_left(until, lo_arr)
            while kv <= n:
                sv = after[kv - 1] if kv > 0 else -INF
                if sv > hi_arr:
                    break
                ev = until[kv] if kv < n else INF
                kv += 1
                if ev < lo_arr or ev < sv:
                    continue
                td = t if t + tau >= sv else sv - tau
                while td + tau < sv:
                    td = nextafter(td, INF)
                td_hi = end if end + tau <= ev else ev - tau
                while td_hi + tau > ev:
                    td_hi = nextafter(td_hi, -INF)
                if td > td_hi:
                    continue
                if runs:
                    i = bisect_right(runs, td - span)
                    if i < len(runs) and runs[i] < td_hi + tau:
                        td = earliest_departure(u, v, td, td_hi, tau)
                        if td is None:
                            continue
                ta = td + tau
                if ta < sv or ta > ev:
                    continue
                nkey = (g, v, kv - 1)
                if ta < best.get(nkey, INF):
                    best[nkey] = ta
                    records.append((rec, v, ta, td, -1))
                    hd = heuristic(g, v)
                    push(heap, (-g, f_of(g, ta + hd), hd, ta, len(records) - 1, g, v, kv - 1, ev))
    return None


def _service_fits(table: Reservations, goal: Goal, park: bool):
    """``(latest starts, earliest starts, release)`` of the safe intervals of ``goal.node`` that hold its service.

    None when the node has no reservation (every time fits) or the goal is "any parking node".
    For the parking goal only the last interval (the one that never ends) counts.
    """
    if goal.node < 0:
        return None
    until = table.free_until.get(goal.node)
    if not until:
        return None
    after = table.free_from[goal.node]
    n = len(until)
    thr: list[float] = []
    starts: list[float] = []
    for k in range(n if park else 0, n + 1):
        s0 = after[k - 1] if k > 0 else -INF
        e0 = until[k] if k < n else INF
        if e0 - max(s0, goal.release) >= goal.service:
            thr.append(e0 - goal.service)
            starts.append(s0)
    return thr, starts, goal.release


def _reconstruct(records, rec: int, num_goals: int, expansions: int) -> Plan:
    """The timed path and service times from the record chain ending at ``rec``."""
    chain = []
    while rec >= 0:
        chain.append(records[rec])
        rec = records[rec][0]
    chain.reverse()
    nodes = [chain[0][1]]
    arrive = [0.0]
    depart: list[float] = []
    served: list[tuple[float, float]] = [(math.nan, math.nan)] * num_goals
    for _, node, t, td, goal in chain[1:]:
        if goal >= 0:
            served[goal] = (td, t)
            continue
        depart.append(td)
        nodes.append(node)
        arrive.append(t)
    depart.append(INF)
    served[num_goals - 1] = (arrive[-1], arrive[-1])
    return Plan(nodes, arrive, depart, served, expansions)
