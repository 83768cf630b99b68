"""The paper's rule baseline: shortest-distance-first dispatch.

Whenever an AGV becomes free (the one free earliest; ties by AGV order), it
takes the pending task whose pickup is nearest to where it stands (ties: the
earlier release, then instance order). Distances are shortest paths (the
solution file's node paths come from one search per leg). Deterministic;
ignores the seed.

Cost: pending tasks are grouped by pickup node, each group a heap by
``(release, index)``, so one decision reads the distances from the AGV's node
to the P pickup nodes still pending (one numpy gather) instead of scanning
every task: O(n (P + log n)) instead of O(n^2) Python steps. With a
``deadline``, the tasks still pending when it passes go, in release order, to
the AGV free earliest (O(log m) each), and ``stats`` says how many.

:func:`oversize` and :func:`fallback_solution` are the guard every heavier
solver uses on inputs its own machinery cannot handle within the limit.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

from hybrid_sched.compiled import CompiledInstance, KeyDistances
from hybrid_sched.evaluator import evaluate, serve
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget

MAX_FULL_TASKS = 2_000
"""Above this many tasks the n x n solvers (local search's link matrix, the GA's batched evaluator, the
policy's padded state, OR-Tools routing) run the rule plan instead (:func:`oversize`)."""
DENSE_SHARE = 0.5
"""A solver that needs the full key-node distance matrix runs only if it costs at most this share of the
time left (:meth:`hybrid_sched.compiled.KeyDistances.dense_seconds`)."""


RULE_GRACE_S = 0.1
"""Seconds past its deadline the rule may still place tasks itself: the first plan of every solver, and what is
returned when nothing else fits. A command's deadline keeps up to 0.25 s for the output, which this grace uses a part
of: with ``--time-limit 1`` on a 50-task grid instance whose start-up took 0.75 s (load 1.5), the plan cut at the
deadline (release order) scored 384,220 against 11,011 for the whole rule plan, which takes 11 ms."""


def dispatch_shortest_first(ci: CompiledInstance, deadline: float | None = None,
                            stats: dict | None = None) -> tuple[tuple[int, ...], ...]:
    """Task orders of the shortest-distance-first rule.

    Parameters
    ----------
    deadline
        A ``time.monotonic()`` value: :data:`RULE_GRACE_S` past it the pending tasks go in release
        order to the AGV free earliest (``stats["rule_cut_after"]`` is then the
        number of tasks placed by the rule itself).
    """
    inst = ci.instance
    n = ci.num_tasks
    routes: list[list[int]] = [[] for _ in range(ci.num_agvs)]
    pos = ci.agv_start.tolist()
    pickup, delivery = ci.pickup.tolist(), ci.delivery.tolist()
    release = ci.release.tolist()
    free = [(a.available_at, i) for i, a in enumerate(inst.agvs)]
    heapq.heapify(free)

    groups: dict[int, list[tuple[float, int]]] = {}
    for j in range(n):
        groups.setdefault(pickup[j], []).append((release[j], j))
    for g in groups.values():
        heapq.heapify(g)
    keys = np.array(sorted(groups), dtype=np.int64)  # pickup nodes with pending tasks
    d = ci.dist
    lean = isinstance(d, KeyDistances) and d.euclidean
    if lean:  # euclidean: the distances to the pickups from their coordinates, as KeyDistances makes them
        kx, ky = d._x[keys], d._y[keys]
        hx_all, hy_all = d._xl, d._yl
    cols = None  # graph and grid maps: the pickup rows as columns (P x K), when they fit 160 MB
    if isinstance(d, KeyDistances) and not lean and d.symmetric:
        d.prefetch(keys)  # undirected map: the pickup rows answer every empty and loaded leg
        if len(keys) * d.shape[0] <= 20_000_000:
            cols = np.stack([d.row(int(k)) for k in keys])
    alive = np.ones(len(keys), dtype=bool)
    dead = np.zeros(len(keys))  # +inf where the pickup node has no pending task left
    num_alive = len(keys)
    placed = 0
    while placed < n:
        if deadline is not None and (placed & 63) == 0 and time.monotonic() > deadline + RULE_GRACE_S:
            break
        t_free, a = heapq.heappop(free)
        here = pos[a]
        if num_alive * 2 < len(keys):  # drop the emptied pickup nodes from the gather
            keys, dead = keys[alive], dead[alive]
            if lean:
                kx, ky = kx[alive], ky[alive]
            if cols is not None:
                cols = cols[alive]
            alive = alive[alive]
        if lean:  # (a k-d tree was slower here: importing scipy.spatial alone costs 0.3 s)
            dx = hx_all[here] - kx
            dy = hy_all[here] - ky
            dd = np.sqrt(dx * dx + dy * dy)
        elif cols is not None:
            dd = cols[:, here] + 0.0
        elif isinstance(d, KeyDistances):
            dd = d.row(here)[keys]  # one cached row per standing node (a fancy index: a copy)
        else:
            dd = np.asarray(d[here, keys], dtype=float)
        dd += dead
        near = np.flatnonzero(dd == dd.min())
        best = min((groups[int(keys[i])][0], int(i)) for i in near.tolist())
        (_, j), i = best
        g = groups[int(keys[i])]
        heapq.heappop(g)
        if not g:
            alive[i] = False
            dead[i] = np.inf
            num_alive -= 1
        routes[a].append(j)
        placed += 1
        done = serve(ci, a, t_free, here, j)[3]
        pos[a] = delivery[j]
        heapq.heappush(free, (done, a))
    if placed < n:
        if stats is not None:
            stats["rule_cut_after"] = placed
        rest = sorted((r, j) for k in keys[alive].tolist() for r, j in groups[int(k)])
        for _, j in rest:
            t_free, a = heapq.heappop(free)
            routes[a].append(j)
            done = serve(ci, a, t_free, pos[a], j)[3]
            pos[a] = delivery[j]
            heapq.heappush(free, (done, a))
    return tuple(tuple(r) for r in routes)


def oversize(ci: CompiledInstance, budget: Budget, *, max_tasks: int = MAX_FULL_TASKS,
             dense: bool = True) -> str | None:
    """Why a solver's own machinery does not fit this input within the limit, or None when it does.

    ``dense``: the solver reads the full key-node distance matrix (its estimated
    cost must be at most :data:`DENSE_SHARE` of the time left, and 256 MiB).
    """
    if ci.num_tasks > max_tasks:
        return f"{ci.num_tasks} tasks, above the {max_tasks} this solver handles within a time limit"
    if dense and not ci.dense_ok(DENSE_SHARE * budget.remaining()):
        k = len(ci.key_nodes)
        return (f"the full distance matrix of {k} key nodes would take about "
                f"{ci.dist.dense_seconds():.1f} s, more than {DENSE_SHARE:g} of the {budget.remaining():.1f} s left")
    return None


def fallback_solution(ci: CompiledInstance, budget: Budget, name: str, reason: str, seed: int = 0,
                      t0: float | None = None, routes=None, stats: dict | None = None) -> Solution:
    """The rule plan (``routes`` when already made) under ``name``, ``stats.fallback`` saying why (:func:`oversize`)."""
    t0 = time.perf_counter() if t0 is None else t0
    stats = {**(stats or {}), "fallback": "rule", "fallback_reason": reason}
    if routes is None:
        routes = dispatch_shortest_first(ci, deadline=budget.deadline, stats=stats)
    return build_solution(ci, name, routes, _claim(ci, routes), runtime_s=time.perf_counter() - t0, seed=seed,
                          stats=stats)


def _claim(ci: CompiledInstance, routes) -> str:
    """``feasible`` when the evaluator finds every hard constraint met, else ``unknown`` (shown, not claimed)."""
    return "feasible" if evaluate(ci, routes).is_valid else "unknown"


class RuleSolver:
    """Shortest-distance-first dispatch (deterministic)."""

    name = "rule"

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        stats: dict = {}
        routes = dispatch_shortest_first(ci, deadline=budget.deadline, stats=stats)
        return build_solution(ci, self.name, routes, _claim(ci, routes), runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)
