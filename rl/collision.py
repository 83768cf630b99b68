"""The collision-aware mode of the dispatch environment (issue 11, behind ``EnvConfig.collisions``).

The paper's structured reward has a collision term, -500 per conflict event
"where paths are simulated" (``../shared/spec/ippo.md``, Table 1). Here the
paths are the *naive* timed paths of the plan so far: every AGV drives its
shortest paths on the earliest conflict-free timetable (problem.md section 3),
waiting only where the timetable waits (releases, services), and parks at its
last delivery (its start until it has a task), ignoring the others. Their
conflicts (conflicts.md section 3, :func:`hybrid_sched.timed.find_conflicts`)
are the collisions that the executor would have to resolve by waiting; a step
pays :data:`COLLISION_REWARD` for each conflict the new task adds.

Congestion features (:meth:`CollisionTracker.congestion`): for every task, how
many naive stays of the planned AGVs lie at its pickup and at its delivery
node, per AGV of the instance.
"""

from __future__ import annotations

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.timed import Stay, find_conflicts

COLLISION_REWARD = -500.0
"""Reward per conflict event (paper Table 1)."""


class CollisionTracker:
    """Naive timed paths of a growing plan and their conflicts.

    Parameters
    ----------
    ci
        A conflict-aware instance (graph or grid map).
    """

    def __init__(self, ci: CompiledInstance):
        if ci.instance.map.kind == "euclidean":
            raise ValueError("the collision-aware mode needs a graph or grid map (a euclidean map has no lanes)")
        self.ci = ci
        inst = ci.instance
        self.paths: list[list[Stay]] = [[Stay(a.start, 0.0, None)] for a in inst.agvs]
        self.conflicts = 0
        self._free = [float(a.available_at) for a in inst.agvs]
        self._visits: dict[str, int] = {}
        for a in inst.agvs:
            self._visits[a.start] = self._visits.get(a.start, 0) + 1

    def _drive(self, a: int, target: str, leave: float) -> None:
        """AGV ``a`` leaves its last stay at ``leave`` along a shortest path to ``target`` (no move when there)."""
        ci = self.ci
        path = self.paths[a]
        last = path[-1]
        nodes = ci.path(last.node, target)
        if len(nodes) < 2:
            return
        speed = float(ci.instance.agvs[a].speed)
        path[-1] = Stay(last.node, last.arrive, max(leave, last.arrive))
        t = path[-1].depart
        for u, v in zip(nodes, nodes[1:]):
            t = t + ci.lane_lengths(u, v)[0] / speed
            path.append(Stay(v, t, t))
            self._visits[v] = self._visits.get(v, 0) + 1

    def add(self, a: int, task: int, pickup_end: float, completion: float) -> int:
        """Append ``task`` to AGV ``a`` (served at its earliest times) and return the change in conflicts.

        ``pickup_end`` and ``completion`` are the task's times in the earliest timetable
        (:func:`hybrid_sched.evaluator.serve`); the AGV left its last stay when it became free.
        """
        t = self.ci.instance.tasks[task]
        path = self.paths[a]
        self._drive(a, t.pickup, self._free[a])
        path[-1] = Stay(t.pickup, path[-1].arrive, max(pickup_end, path[-1].arrive))  # the service (and release wait)
        self._drive(a, t.delivery, pickup_end)
        path[-1] = Stay(t.delivery, path[-1].arrive, None)  # parked until its next task
        self._free[a] = completion
        before = self.conflicts
        self.conflicts = len(find_conflicts(self.ci, self.paths))
        return self.conflicts - before

    def congestion(self) -> np.ndarray:
        """``(num_tasks, 2)``: naive stays at each task's pickup and delivery node, per AGV of the instance."""
        inst = self.ci.instance
        m = max(1, len(inst.agvs))
        return np.array([[self._visits.get(t.pickup, 0) / m, self._visits.get(t.delivery, 0) / m]
                         for t in inst.tasks], dtype=np.float32).reshape(len(inst.tasks), 2)
