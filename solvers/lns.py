"""CP-SAT large-neighbourhood search over route suffixes (a stage of :mod:`solvers.portfolio`).

A neighbourhood is a set of tasks to free: the route *suffixes* of a few
AGVs (each AGV then starts where and when its fixed prefix ends,
:func:`sub_instance`), at most ``free`` tasks in all, chosen around a seed
task by one of three strategies (:func:`pick_neighbourhood`):

``confidence``
    the task whose AGV a preference matrix ``pref[j, a]`` (the policy's, in
    the hybrid) was least sure of; its AGV and the AGVs preferred next
    (without ``pref``: like ``random``);
``latest``
    the AGV finishing last and the one finishing first;
``random``
    a random served task's AGV.

On the other AGVs of the set, the tasks starting after the seed task's start
are freed (the same stretch of time). The sub-instance is solved by CP-SAT
hinted with the current suffixes (:func:`lns_move`); the move is accepted
only when the *full* plan ranks better (:func:`hybrid_sched.evaluator.plan_key`;
makespan and balance are global).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate
from solvers.base import Budget
from solvers.incumbent import Incumbent

STRATEGIES = ("confidence", "latest", "random")
MAX_FREE_TASKS = 12
"""Most tasks one LNS move frees (below ``solvers.cpsat.ROUTE_MAX_TASKS``, so the route model runs)."""


def sub_instance(ci: CompiledInstance, agvs: list[int], tasks: list[int],
                 starts: list[tuple[int, float, float] | None] | None = None) -> CompiledInstance:
    """The instance restricted to ``agvs`` and ``tasks``, sharing ``ci``'s distance matrix.

    ``starts[i]``, when given, moves AGV ``agvs[i]`` to ``(key node index, available_at, distance
    already travelled)``: the state after a fixed prefix of its route (its range shrinks by that
    distance).
    """
    inst = ci.instance
    sub_agvs, keys = [], []
    for i, a in enumerate(agvs):
        agv, key = inst.agvs[a], int(ci.agv_start[a])
        state = None if starts is None else starts[i]
        if state is not None:
            key, t_free, used = state
            agv = replace(agv, start=ci.key_nodes[key], available_at=float(t_free),
                          max_distance=None if agv.max_distance is None else max(0.0, agv.max_distance - used))
        sub_agvs.append(agv)
        keys.append(key)
    sub = replace(inst, name=f"{inst.name}[lns]", agvs=tuple(sub_agvs), tasks=tuple(inst.tasks[j] for j in tasks))
    return CompiledInstance(instance=sub, key_nodes=ci.key_nodes, dist=ci.dist,
                            agv_start=np.asarray(keys, dtype=np.int64), pickup=np.asarray(ci.pickup)[tasks],
                            delivery=np.asarray(ci.delivery)[tasks])


def cpsat_solve(sub: CompiledInstance, budget: Budget, time_s: float, seed: int, hint):
    """One CP-SAT solve of ``sub`` for ``time_s`` seconds, hinted with ``hint`` (routes of ``sub``)."""
    from solvers.cpsat import CpSatSolver

    sub_budget = Budget(time_limit_s=time_s, deadline=time.monotonic() + time_s, workers=budget.workers,
                        deterministic=budget.deterministic)
    return CpSatSolver().solve(sub, sub_budget, seed=seed, hint_routes=hint)


def pick_neighbourhood(strategy: str, ci: CompiledInstance, best: Incumbent, pref, size: int, free: int, rng):
    """AGVs of a neighbourhood and, per AGV, how many of its first tasks stay fixed.

    Parameters
    ----------
    strategy
        One of :data:`STRATEGIES`.
    best
        The incumbent (its routes and evaluation).
    pref
        ``(n, m)`` AGV preferences per task, or None.
    size, free
        AGVs in the neighbourhood and tasks to free (about; at least one per AGV).
    """
    m, n = ci.num_agvs, ci.num_tasks
    routes = best.routes
    agv_of = np.full(n, -1)
    pos = np.zeros(n, dtype=int)
    for a, r in enumerate(routes):
        agv_of[list(r)] = a
        pos[list(r)] = np.arange(len(r))
    served = np.flatnonzero(agv_of >= 0)
    chosen: list[int] = []
    seed_task = None
    if strategy == "confidence" and pref is not None and served.size:
        conf = pref[served, agv_of[served]] + 1e-6 * rng.random(served.size)
        seed_task = int(served[np.argmin(conf)]) if rng.random() < 0.5 else \
            int(served[rng.choice(np.argsort(conf)[:max(1, served.size // 5)])])
        chosen.append(int(agv_of[seed_task]))
        chosen.extend(int(b) for b in np.argsort(-pref[seed_task], kind="stable") if int(b) != chosen[0])
        chosen = chosen[:size]
    elif strategy == "latest":
        finish = np.asarray(best.ev.agv_finish, dtype=float)
        chosen = [int(np.argmax(finish))]
        low = int(np.argmin(finish))
        if low != chosen[0] and size > 1:
            chosen.append(low)
    elif served.size:
        seed_task = int(rng.choice(served))
        chosen.append(int(agv_of[seed_task]))
    rest = [a for a in rng.permutation(m).tolist() if a not in chosen]
    chosen = sorted(chosen + rest[:size - len(chosen)])
    per = max(1, free // len(chosen))
    keep = {}
    t_cut = None if seed_task is None else float(best.ev.pickup_start[seed_task])
    for a in chosen:
        r = routes[a]
        if seed_task is not None and a == agv_of[seed_task]:
            k = int(pos[seed_task])
        elif t_cut is not None:
            starts = np.asarray([best.ev.pickup_start[j] for j in r], dtype=float)
            k = int(np.searchsorted(starts, t_cut))
        else:
            k = 0
        keep[a] = max(k, len(r) - per)
    return chosen, keep


def lns_move(ci: CompiledInstance, agvs: list[int], keep: dict, best: Incumbent, time_s: float, budget: Budget,
             seed: int, strategy: str) -> float:
    """Re-solve the freed suffixes of ``agvs`` (hinted with the current ones); the gain if accepted.

    The new plan is offered to ``best`` (source ``lns:<strategy>``), which
    keeps it only when it ranks better; returns the objective gain (at least
    ``1e-12`` when accepted: an invalid plan made valid may cost objective)
    or 0.
    """
    tasks = sorted(j for a in agvs for j in best.routes[a][keep[a]:])
    if not tasks or time_s <= 0:
        return 0.0
    starts = None
    if any(keep.values()):
        prefix_ev = evaluate(ci, [best.routes[a][:keep.get(a, 0)] for a in range(ci.num_agvs)])
        back = ci.instance.constraints.return_to_start
        starts = []
        for a in agvs:
            if not keep[a]:
                starts.append(None)
                continue
            last = best.routes[a][keep[a] - 1]
            end = int(ci.delivery[last])
            used = float(prefix_ev.agv_distance[a]) - (float(ci.dist[end, ci.agv_start[a]]) if back else 0.0)
            starts.append((end, float(prefix_ev.completion[last]), used))
    sub = sub_instance(ci, agvs, tasks, starts)
    index = {j: k for k, j in enumerate(tasks)}
    hint = [tuple(index[j] for j in best.routes[a][keep[a]:]) for a in agvs]
    sol = cpsat_solve(sub, budget, time_s, seed, hint)
    if sol.routes is None:
        return 0.0
    routes = list(best.routes)
    for i, a in enumerate(agvs):
        routes[a] = tuple(best.routes[a][:keep[a]]) + tuple(tasks[k] for k in sol.routes[i])
    before = best.ev.objective
    if best.offer(ci, routes, f"lns:{strategy}"):
        return max(before - best.ev.objective, 1e-12)
    return 0.0
