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

:func:`search` runs the moves: a selector (:mod:`solvers.guidance`) picks
each move's strategy and size and is told its reward (per cent of the
objective gained per second of sub-solve); a (neighbourhood, sub-plan) pair
already tried is not tried again; between bursts of moves the caller's
local-search turn runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import evaluate
from solvers.base import Budget
from solvers.guidance import DEFAULT_SELECTOR, Arm, Candidate, History, Selector, candidate_features, make_selector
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


def move_reward(gain: float, before: float, seconds: float) -> float:
    """A move's reward: ``gain`` in per cent of the objective ``before`` it, per second of sub-solve."""
    return 100.0 * gain / max(abs(before), 1e-9) / max(seconds, 1e-3)


@dataclass
class LnsContext:
    """What a selector sees at a move (:class:`solvers.guidance.Context`): the incumbent and the history."""

    ci: CompiledInstance
    best: Incumbent
    pref: np.ndarray | None
    rng: np.random.Generator
    history: History

    @property
    def num_agvs(self) -> int:
        return self.ci.num_agvs

    def propose(self, arm: Arm) -> Candidate:
        """The neighbourhood ``arm`` frees from the incumbent now, with its features."""
        agvs, keep = pick_neighbourhood(arm.strategy, self.ci, self.best, self.pref, arm.agvs, arm.free, self.rng)
        return Candidate(arm, agvs, keep, self.features(arm, agvs, keep))

    def features(self, arm: Arm, agvs: list[int], keep: dict[int, int]) -> np.ndarray:
        return candidate_features(self.ci, self.best.ev, self.best.routes, arm, agvs, keep, self.history)


def search(ci: CompiledInstance, budget: Budget, seed: int, best: Incumbent, stats: dict, rng: np.random.Generator,
           *, selector: Selector | str = DEFAULT_SELECTOR, pref=None, strategies: tuple[str, ...] = STRATEGIES,
           agvs: int = 2, free: int = 8, slice_s: float = 1.0, burst_s: float = float("inf"),
           ls_turn: Callable[[bool], None] | None = None, mark: Callable[[str], None] | None = None,
           reserve_s: float = 0.05, min_subsolve_s: float = 0.1,
           log: Callable[[dict], None] | None = None) -> str:
    """LNS moves chosen by ``selector`` until the budget ends, ``ls_turn`` every ``burst_s`` seconds.

    Parameters
    ----------
    best
        The incumbent: every move is offered to it (:func:`lns_move`).
    stats
        Receives ``stats["lns"][strategy]`` (tries, accepted, gain),
        ``stats["lns_final"]`` (the last size, the tries) and
        ``stats["lns_selector"]``.
    rng
        All randomness of the moves and of the selector.
    selector
        A :class:`solvers.guidance.Selector` or the name of one
        (:data:`solvers.guidance.SELECTORS`); the default is
        :data:`solvers.guidance.DEFAULT_SELECTOR`.
    pref
        ``(n, m)`` AGV preferences per task (the ``confidence`` strategy), or None.
    strategies
        The strategies of the arms.
    agvs, free
        The first size of the round robin.
    slice_s
        Longest sub-solve.
    burst_s, ls_turn
        After ``burst_s`` seconds of moves, ``ls_turn(False)`` (the caller's local-search turn) runs;
        when no new neighbourhood is left, ``ls_turn(True)`` (a turn with all the time left) ends the
        search.
    mark
        Called with ``"lns:<strategy>"`` after each accepted move (the caller's timeline).
    log
        Called with one dict per finished move (features, reward, seconds): the training log of
        :mod:`solvers.guidance_train`.

    Returns
    -------
    str
        Why the moves ended: ``"iterations"`` (``budget.iterations`` moves),
        ``"exhausted"`` (no new neighbourhood) or ``""`` (the clock).
    """
    m = ci.num_agvs
    if isinstance(selector, str):
        selector = make_selector(selector, strategies, m, agvs, free, MAX_FREE_TASKS)
    history = History()
    ctx = LnsContext(ci, best, pref, rng, history)
    rec = stats.setdefault("lns", {})
    for s in strategies:
        rec.setdefault(s, {"tries": 0, "accepted": 0, "gain": 0.0})
    stats["lns_selector"] = selector.name
    tried: set = set()
    skips = turn = tries = 0
    reason = ""
    arm = Arm(strategies[0], min(agvs, m), free)
    burst_start = time.monotonic()
    while budget.remaining() > reserve_s + min_subsolve_s:
        if ls_turn is not None and time.monotonic() - burst_start >= burst_s:
            ls_turn(False)
            burst_start = time.monotonic()
            continue
        if budget.iterations is not None and tries >= budget.iterations:
            reason = "iterations"
            break
        if selector.exhausted(skips):
            reason = "exhausted"
            if ls_turn is not None:
                ls_turn(True)  # the rest of the time to local search (it ends by its own stall rule)
            break
        choice = selector.choose(ctx, rng)
        turn += 1
        if isinstance(choice, Candidate):
            arm, hood, keep = choice.arm, choice.agvs, choice.keep
        else:
            arm = choice
            hood, keep = pick_neighbourhood(arm.strategy, ci, best, pref, arm.agvs, arm.free, rng)
        key = (tuple(hood), tuple(keep[a] for a in hood), tuple(best.routes[a] for a in hood))
        if key in tried or not any(len(best.routes[a]) > keep[a] for a in hood):
            skips += 1
            selector.skip(arm)
            continue
        tried.add(key)
        skips = 0
        tries += 1
        features = None
        if log is not None:
            features = choice.features if isinstance(choice, Candidate) else ctx.features(arm, hood, keep)
        time_s = min(slice_s, budget.remaining() - reserve_s)
        before = best.ev.objective
        start = time.monotonic()
        gain = lns_move(ci, hood, keep, best, time_s, budget, seed + turn, arm.strategy)
        spent = time.monotonic() - start
        # under Budget.deterministic the reward divides by the slice, not by a clock reading
        reward = move_reward(gain, before, time_s if budget.deterministic else spent)
        selector.update(arm, reward)
        history.record(arm, reward)
        r = rec[arm.strategy]
        r["tries"] += 1
        if gain > 0:
            r["accepted"] += 1
            r["gain"] += gain
            if mark is not None:
                mark(f"lns:{arm.strategy}")
        if log is not None:
            log({"strategy": arm.strategy, "agvs": arm.agvs, "free": arm.free, "features": features.tolist(),
                 "gain": gain, "before": before, "seconds": round(spent, 4), "slice_s": round(time_s, 4),
                 "reward": reward, "move": tries})
    stats["lns_final"] = {"agvs": arm.agvs, "free_tasks": arm.free, "tries": tries}
    return reason
