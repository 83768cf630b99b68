"""The reservation table of the executor: who is where, and who runs which edge, when.

Prioritised planning (:mod:`hybrid_sched.execute`) plans one AGV at a time
against the stays and edge runs of the AGVs planned before it. This table
holds them in the form the safe-interval search (:mod:`hybrid_sched.sipp`)
reads:

- per node, the stays ``[arrive, depart]`` of the planned AGVs, sorted (stays
  of different AGVs at one node never overlap once planned, so sorting by
  ``arrive`` sorts them by ``depart`` too); with clearance ``c`` a new stay
  ``[a, d]`` is safe between stays ``k-1`` and ``k`` when ``a >= depart[k-1] + c``
  and ``d + c <= arrive[k]`` (conflicts.md section 3, node rule);
- per undirected edge, the runs ``(depart, arrive, from_node)`` sorted by
  departure, for the head-on and overtaking rules.

Every test here is the predicate of conflicts.md section 3 evaluated on the
same floats the checker reads, so a plan the table accepts is one
:func:`hybrid_sched.timed.find_conflicts` accepts (no rounding gap).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Iterator

INF = math.inf
_EMPTY: list = []


def safe_end(arrive_next: float, c: float) -> float:
    """The latest departure ``d`` with ``d + c <= arrive_next`` (the float closest below ``arrive_next - c``)."""
    if arrive_next == INF:
        return INF
    d = arrive_next - c
    while d + c > arrive_next:
        d = math.nextafter(d, -INF)
    return d


class Reservations:
    """Stays per node and edge runs per undirected edge of the AGVs planned so far.

    Parameters
    ----------
    clearance
        ``c`` of conflicts.md: how long a node stays blocked after an AGV left it.

    num_nodes
        Nodes of the map (edge ``{u, v}`` is keyed ``min * num_nodes + max``).
    """

    def __init__(self, clearance: float, num_nodes: int):
        self.c = float(clearance)
        self.num_nodes = int(num_nodes)
        self._arr: dict[int, list[float]] = {}
        self._dep: dict[int, list[float]] = {}
        self._who: dict[int, list[int]] = {}
        # per node, for the search: ``free_from[k] = dep[k] + c`` (earliest safe arrival after stay k)
        # and ``free_until[k] = safe_end(arr[k])`` (latest safe departure before stay k)
        self.free_from: dict[int, list[float]] = {}
        self.free_until: dict[int, list[float]] = {}
        self.run_departures: dict[int, list[float]] = {}
        self._runs: dict[int, list[tuple[float, float, int, int]]] = {}
        self.longest_run = 0.0

    # -- writing --------------------------------------------------------------------
    def add_stay(self, node: int, arrive: float, depart: float, agv: int) -> None:
        """Reserve ``node`` over ``[arrive, depart]`` (``depart`` inf: parked) for ``agv``."""
        arr = self._arr.setdefault(node, [])
        i = bisect_right(arr, arrive)
        arr.insert(i, arrive)
        self._dep.setdefault(node, []).insert(i, depart)
        self._who.setdefault(node, []).insert(i, agv)
        self.free_from.setdefault(node, []).insert(i, depart + self.c)
        self.free_until.setdefault(node, []).insert(i, safe_end(arrive, self.c))

    def remove_stay(self, node: int, arrive: float, agv: int) -> None:
        """Drop the stay of ``agv`` at ``node`` that arrives at ``arrive``."""
        arr, who = self._arr[node], self._who[node]
        i = bisect_left(arr, arrive)
        while who[i] != agv or arr[i] != arrive:
            i += 1
        del arr[i], self._dep[node][i], who[i], self.free_from[node][i], self.free_until[node][i]

    def add_run(self, u: int, v: int, depart: float, arrive: float, agv: int) -> None:
        """Reserve the run of ``agv`` over edge ``u -> v`` in ``(depart, arrive)``."""
        key = u * self.num_nodes + v if u < v else v * self.num_nodes + u
        deps = self.run_departures.setdefault(key, [])
        i = bisect_right(deps, depart)
        deps.insert(i, depart)
        self._runs.setdefault(key, []).insert(i, (depart, arrive, u, agv))
        if arrive - depart > self.longest_run:
            self.longest_run = arrive - depart

    def remove_run(self, u: int, v: int, depart: float, agv: int) -> None:
        """Drop the run of ``agv`` over ``u -> v`` that departs at ``depart``."""
        key = u * self.num_nodes + v if u < v else v * self.num_nodes + u
        deps, runs = self.run_departures[key], self._runs[key]
        i = bisect_left(deps, depart)
        while runs[i][3] != agv or runs[i][0] != depart:
            i += 1
        del deps[i], runs[i]

    def add_path(self, nodes: list[int], arrive: list[float], depart: list[float], agv: int) -> None:
        """Reserve a whole timed path (index form; the last ``depart`` inf)."""
        for k, v in enumerate(nodes):
            self.add_stay(v, arrive[k], depart[k], agv)
            if k + 1 < len(nodes):
                self.add_run(v, nodes[k + 1], depart[k], arrive[k + 1], agv)

    def remove_path(self, nodes: list[int], arrive: list[float], depart: list[float], agv: int) -> None:
        """Undo :meth:`add_path`."""
        for k, v in enumerate(nodes):
            self.remove_stay(v, arrive[k], agv)
            if k + 1 < len(nodes):
                self.remove_run(v, nodes[k + 1], depart[k], agv)

    # -- reading --------------------------------------------------------------------
    def stays(self, node: int) -> tuple[list[float], list[float]]:
        """The sorted ``(arrive, depart)`` lists of ``node`` (read only)."""
        return self._arr.get(node, _EMPTY), self._dep.get(node, _EMPTY)

    def intervals(self, node: int, lo: float, hi: float) -> Iterator[tuple[int, float, float]]:
        """Safe intervals ``(k, start, end)`` of ``node`` that meet ``[lo, hi]``, in time order.

        Interval ``k`` lies between stay ``k - 1`` and stay ``k``: a stay ``[a, d]``
        with ``start <= a`` and ``d <= end`` conflicts with none of them.
        """
        until = self.free_until.get(node)
        if not until:
            yield 0, -INF, INF
            return
        after = self.free_from[node]
        n = len(until)
        k = bisect_left(until, lo)
        while k <= n:
            start = after[k - 1] if k > 0 else -INF
            if start > hi:
                return
            end = until[k] if k < n else INF
            if end >= lo and end >= start:
                yield k, start, end
            k += 1

    def interval_at(self, node: int, t: float) -> tuple[int, float, float] | None:
        """The safe interval of ``node`` holding time ``t``, None when ``t`` is blocked."""
        for k, start, end in self.intervals(node, t, t):
            if start <= t <= end:
                return k, start, end
        return None

    def earliest_departure(self, u: int, v: int, lo: float, hi: float, tau: float) -> float | None:
        """Earliest ``td`` in ``[lo, hi]`` whose run ``u -> v`` over ``(td, td + tau)`` meets no run.

        Head-on (a run ``v -> u`` whose open interval overlaps) and overtaking (a run
        ``u -> v`` that left earlier and arrives later, or later and earlier). None when
        every departure in the window is taken.
        """
        key = u * self.num_nodes + v if u < v else v * self.num_nodes + u
        deps = self.run_departures.get(key)
        if not deps:
            return lo
        runs = self._runs[key]
        td = lo
        span = self.longest_run
        for _ in range(4 * len(runs) + 8):
            moved = False
            i = bisect_right(deps, td - span - 1e-9 * (1.0 + abs(td)))
            n = len(runs)
            while i < n:
                d2, a2, f2, _ = runs[i]
                ta = td + tau
                if d2 >= ta:
                    break  # no later run can meet this one
                if f2 != u:
                    if td < a2 and d2 < ta:  # head-on: leave once it has arrived
                        td = a2
                        moved = True
                elif td < d2 and ta > a2:  # it leaves after and arrives before: leave after it does
                    td = d2 if d2 > td else math.nextafter(td, INF)
                    moved = True
                elif d2 < td and a2 > ta:  # overtaking it: arrive no earlier than it does
                    nt = a2 - tau
                    td = nt if nt > td else math.nextafter(td, INF)
                    moved = True
                if td > hi:
                    return None
                i += 1
            if not moved:
                return td
        return None
