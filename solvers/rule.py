"""The paper's rule baseline: shortest-distance-first dispatch.

Whenever an AGV becomes free (the one free earliest; ties by AGV order), it
takes the pending task whose pickup is nearest to where it stands (ties: the
earlier release, then instance order). Distances are shortest paths (the
solution file's node paths come from A*). Deterministic; ignores the seed.
"""

from __future__ import annotations

import heapq
import time

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate, serve
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget


def dispatch_shortest_first(ci: CompiledInstance) -> tuple[tuple[int, ...], ...]:
    """Task orders of the shortest-distance-first rule."""
    inst = ci.instance
    dist = ci.dist
    pending = set(range(ci.num_tasks))
    routes: list[list[int]] = [[] for _ in range(ci.num_agvs)]
    pos = ci.agv_start.tolist()
    pickup, delivery = ci.pickup.tolist(), ci.delivery.tolist()
    release = ci.release.tolist()
    free = [(a.available_at, i) for i, a in enumerate(inst.agvs)]
    heapq.heapify(free)
    while pending:
        t_free, a = heapq.heappop(free)
        here = pos[a]
        j = min(pending, key=lambda j: (dist[here, pickup[j]], release[j], j))
        pending.remove(j)
        routes[a].append(j)
        done = serve(ci, a, t_free, here, j)[3]
        pos[a] = delivery[j]
        heapq.heappush(free, (done, a))
    return tuple(tuple(r) for r in routes)


class RuleSolver:
    """Shortest-distance-first dispatch (deterministic)."""

    name = "rule"

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        routes = dispatch_shortest_first(ci)
        ev_status = "feasible"
        if not evaluate(ci, routes).is_valid:
            ev_status = "unknown"  # a hard constraint is broken: shown, not claimed
        return build_solution(ci, self.name, routes, ev_status, runtime_s=time.perf_counter() - t0, seed=seed)
