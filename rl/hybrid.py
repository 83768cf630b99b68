"""The ``hybrid`` solver: policy proposals, QP repair and CP-SAT large-neighbourhood search.

Anytime, within ``budget.remaining()`` end to end:

1. **Rule.** The shortest-distance-first schedule is the first incumbent
   (milliseconds), and what is returned if anything later fails (the
   exception is logged and recorded in ``stats["errors"]``; the best valid
   incumbent found before the failure is kept, which is never worse).
2. **Proposals** (as soon as the policy has loaded; loading torch and the
   weights runs in a background thread, as in :class:`rl.solver.RlSolver`,
   and the search of step 4 runs meanwhile; the thread starts at once on
   instances of more than :data:`FULL_FIRST_MAX_TASKS` tasks, and after the
   first whole-instance CP-SAT solve on smaller ones, and only with at least
   :data:`MIN_LOAD_BUDGET_S` seconds left (or when :meth:`HybridSolver.load`
   was called before), because importing torch
   beside CP-SAT cost it proofs it finds alone at a 2 s limit; torch runs on
   one thread, as more made a 50-task rollout 50x slower on the shared
   2-core machine).
   One greedy rollout and ``samples`` sampled rollouts of the IPPO policy
   (:func:`rl.decode.decode`, the samples in one batch). The per-task AGV
   preferences ``P[j, a]`` are the *frequencies* with which task ``j`` went to
   AGV ``a`` across the finished rollouts (greedy included), not the policy's
   action probabilities (those are conditional on a partial plan). Every
   rollout is a candidate.
3. **QP repair** (:mod:`rl.repair_qp`): ``P`` projected onto the continuous
   relaxation with work prices, zeta-balance and due-capacity rows, rounded by
   argmax; the rounded allocation is sequenced in the order of the best
   rollout (each task at its completion time there) and is a candidate.
4. **LNS.** Repeatedly free the tasks of a few AGVs and re-solve that
   sub-instance (the freed AGVs and their tasks, on the same distance matrix)
   with :class:`solvers.cpsat.CpSatSolver`; a move is accepted only when the
   *full* plan improves under :func:`hybrid_sched.evaluator.evaluate`
   (makespan and balance are global, the sub-instance's objective is not).
   AGV subsets come from three strategies taken in turn: ``confidence`` (the
   AGV of the task whose assignment the policy was least sure of, plus that
   task's next most frequent AGV), ``latest`` (the AGV finishing last plus the
   one finishing first) and ``random``; each is filled up to the neighbourhood
   size with random AGVs. A (subset, sub-plan) pair already re-solved is not
   tried again; when every strategy fails in a row the neighbourhood grows by
   one AGV, up to the whole fleet (then it is one CP-SAT solve of the full
   instance with the time left; instances of at most
   :data:`FULL_FIRST_MAX_TASKS` tasks, or with at most ``neighbourhood``
   AGVs, start with it); after the full solve, subsets cycle through 1 to
   ``m - 1`` AGVs. ``stats["lns"]`` counts tries, accepted moves and
   objective gain per strategy (and ``full``).

Status through :func:`hybrid_sched.solution.build_solution`: ``feasible``
when the evaluator finds the plan valid, else ``unknown``; ``optimal`` (with
CP-SAT's bound) only when a CP-SAT solve of the *full* instance proved
optimality and the returned plan is no worse than its solution. The
checkpoint's learned Lagrange multipliers are not used: the shipped model was
trained without the dynamic penalty, and the search scores with the
evaluator's objective only.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import Evaluation, evaluate
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget

logger = logging.getLogger(__name__)

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "default"
RESERVE_S = 0.1
"""Seconds kept back from the budget for building the solution (and CP-SAT overrun)."""
MIN_SUBSOLVE_S = 0.2
"""No sub-solve is started with less time than this left."""
FULL_FIRST_MAX_TASKS = 14
"""Instances of at most this many tasks start with one CP-SAT solve of the whole instance
(``solvers.cpsat.ROUTE_MAX_TASKS``: its route model proves most of them quickly)."""
MIN_LOAD_BUDGET_S = 4.0
"""The policy is loaded only when at least this many seconds are left (or it was loaded before)."""
FREE_MAX_TASKS = 8
"""Most tasks one LNS move frees (the last ones of each chosen AGV's route)."""
MAX_SUBSOLVE_S = 1.5
"""Longest time one LNS sub-solve may take (the full-instance solve takes what is left)."""
STRATEGIES = ("confidence", "latest", "random")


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


class _Best:
    """The incumbent: valid beats invalid, then the lower objective."""

    def __init__(self) -> None:
        self.ev: Evaluation | None = None
        self.routes: tuple[tuple[int, ...], ...] | None = None
        self.source = ""

    def offer(self, ci: CompiledInstance, routes, source: str) -> bool:
        routes = tuple(tuple(int(j) for j in r) for r in routes)
        ev = evaluate(ci, routes)
        if self.ev is not None and (self.ev.is_valid, -self.ev.objective) >= (ev.is_valid, -ev.objective):
            return False
        self.ev, self.routes, self.source = ev, routes, source
        return True


class HybridSolver:
    """Rule, then policy proposals + QP repair, then CP-SAT LNS; see the module docstring.

    Parameters
    ----------
    checkpoint
        Path stem of the policy checkpoint (default the shipped ``rl/models/default``).
    samples
        Sampled rollouts besides the greedy one.
    neighbourhood
        Initial number of AGVs freed per LNS move.
    subsolve_share
        Share of the time limit one sub-solve may use (at least :data:`MIN_SUBSOLVE_S`).
    """

    name = "hybrid"

    def __init__(self, checkpoint: str | Path | None = None, samples: int = 32, neighbourhood: int = 2,
                 subsolve_share: float = 0.1) -> None:
        if samples < 0:
            raise ValueError(f"samples: must be >= 0, got {samples}")
        if neighbourhood < 1:
            raise ValueError(f"neighbourhood: must be >= 1, got {neighbourhood}")
        if not 0.0 < subsolve_share <= 1.0:
            raise ValueError(f"subsolve_share: must be in (0, 1], got {subsolve_share}")
        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.samples = int(samples)
        self.neighbourhood = int(neighbourhood)
        self.subsolve_share = float(subsolve_share)
        self._loaded = None
        self._load_error: BaseException | None = None
        self._loader: threading.Thread | None = None
        self._lock = threading.Lock()

    def _start_loading(self) -> threading.Thread:
        with self._lock:
            if self._loader is None:
                # Not a daemon: an interpreter exiting while torch is half imported in a daemon thread
                # can abort the process ("terminate called without an active exception"); exit waits.
                self._loader = threading.Thread(target=self._load, name="hybrid-model-load", daemon=False)
                self._loader.start()
            return self._loader

    def load(self) -> None:
        """Load the policy now (blocking); ``solve`` then uses it from its first milliseconds.

        Raises
        ------
        Exception
            Whatever loading the checkpoint raised.
        """
        self._start_loading().join()
        if self._load_error is not None:
            raise self._load_error

    def _load(self) -> None:
        try:
            from rl.train import load_agent

            self._loaded = load_agent(self.checkpoint)
        except BaseException as exc:  # reported in solve()
            self._load_error = exc

    # ---------------------------------------------------------------- solve
    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        t0 = time.perf_counter()
        from solvers.rule import dispatch_shortest_first

        best = _Best()
        best.offer(ci, dispatch_shortest_first(ci), "rule")
        stats: dict = {"rule_objective": best.ev.objective, "checkpoint": str(self.checkpoint), "errors": [],
                       "lns": {s: {"tries": 0, "accepted": 0, "gain": 0.0} for s in STRATEGIES + ("full",)}}
        status_bound: tuple[str, float | None] = ("", None)
        try:
            status_bound = self._search(ci, budget, seed, best, stats, t0)
        except Exception as exc:  # anytime: keep the incumbent, say what failed
            logger.exception("hybrid on %s failed; returning the best schedule so far (%s)", ci.instance.name,
                             best.source)
            stats["errors"].append("".join(traceback.format_exception_only(type(exc), exc)).strip())
        stats["best_source"] = best.source
        ev = best.ev
        status, bound = status_bound
        if status != "optimal" or bound is None:
            status, bound = ("feasible" if ev.is_valid else "unknown"), None
        return build_solution(ci, self.name, best.routes, status, bound=bound, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)

    def _search(self, ci, budget: Budget, seed: int, best: _Best, stats: dict, t0: float):
        rng = np.random.default_rng(seed)
        m = ci.num_agvs
        pref: np.ndarray | None = None
        box: dict = {"stop": threading.Event(), "go": threading.Event()}
        worker = threading.Thread(target=self._propose_bg, args=(ci, budget, seed, box, t0), daemon=False,
                                  name="hybrid-proposals")
        worker.start()
        consumed = False
        n = ci.num_tasks
        # Small instances: CP-SAT's route model often proves the whole instance within a second or two,
        # so the first neighbourhood is the whole fleet; else subsets of `neighbourhood` AGVs.
        size = m if (n <= FULL_FIRST_MAX_TASKS or m <= self.neighbourhood) else self.neighbourhood
        if size < m or self._loaded is not None or self._load_error is not None:
            box["go"].set()  # else the model loads after the full solve: importing torch slows CP-SAT
        fails = 0
        skips = 0
        tried: set = set()
        turn = 0
        proven: tuple[str, float | None] = ("", None)
        slice_s = max(MIN_SUBSOLVE_S, min(MAX_SUBSOLVE_S, self.subsolve_share * budget.time_limit_s))

        def consume() -> np.ndarray | None:
            stats.update(box.get("stats", {}))
            if "error" in box:
                stats["errors"].append(box["error"])
            for routes, source in box.get("candidates", ()):
                best.offer(ci, routes, source)
            return box.get("pref")

        def grow(k: int) -> int:
            # After the full solve, subsets cycle through sizes 1..m-1 (the tabu set skips repeats).
            if stats["lns"]["full"]["tries"]:
                return k + 1 if k + 1 < m else 1
            return k + 1

        while budget.remaining() > RESERVE_S + MIN_SUBSOLVE_S:
            if not consumed and not worker.is_alive():
                consumed = True
                pref = consume()
            full_done = stats["lns"]["full"]["tries"] > 0
            if (full_done and m == 1) or skips > 4 * m * len(STRATEGIES):
                # Nothing left to search: only the proposals can still help.
                if consumed:
                    break
                worker.join(timeout=max(0.0, budget.remaining() - RESERVE_S))
                continue
            if size >= m and full_done:
                size = grow(size)
            if size >= m:
                agvs, strategy = list(range(m)), "full"
                time_s = budget.remaining() - RESERVE_S
            else:
                strategy = STRATEGIES[turn % len(STRATEGIES)]
                turn += 1
                agvs = self._pick(strategy, ci, best, pref, size, rng)
                key = (tuple(agvs), tuple(best.routes[a] for a in agvs))
                if key in tried:
                    agvs = self._pick("random", ci, best, pref, size, rng)
                    key = (tuple(agvs), tuple(best.routes[a] for a in agvs))
                if key in tried:
                    skips += 1
                    fails += 1
                    if fails >= len(STRATEGIES):
                        size, fails = grow(size), 0
                    continue
                tried.add(key)
                skips = 0
                time_s = min(slice_s, budget.remaining() - RESERVE_S)
            gain, sol = self._lns_move(ci, agvs, best, time_s, budget, seed + turn, strategy)
            box["go"].set()
            rec = stats["lns"][strategy]
            rec["tries"] += 1
            if gain > 0:
                rec["accepted"] += 1
                rec["gain"] += gain
                fails = 0
            else:
                fails += 1
                if fails >= 2 * len(STRATEGIES):
                    size, fails = grow(size), 0
            if (strategy == "full" and sol is not None and sol.status == "optimal" and sol.bound is not None
                    and best.ev.is_valid and best.ev.objective <= sol.objective + 1e-9 * max(1.0, abs(sol.objective))):
                proven = ("optimal", float(sol.bound))
                break  # nothing can beat a proven optimum
        box["stop"].set()
        box["go"].set()
        if not consumed and box.get("busy"):
            # A thread still running torch when the interpreter exits can abort the process: let the
            # rollouts stop at their next check (they are short), within the budget.
            worker.join(timeout=max(0.0, budget.remaining() - RESERVE_S / 2))
        if not consumed and not worker.is_alive():
            consume()
        elif not consumed:
            stats.setdefault("rl", "the policy's proposals were not ready within the time limit")
        stats["lns_final_size"] = size
        return proven

    def _propose_bg(self, ci, budget: Budget, seed: int, box: dict, t0: float) -> None:
        """Thread body: wait for the model, then fill ``box`` with candidates, ``pref`` and stats."""
        try:
            box["go"].wait(timeout=max(0.0, budget.remaining() - RESERVE_S))
            if box["stop"].is_set():
                return
            if self._loader is None and budget.remaining() < MIN_LOAD_BUDGET_S:
                # Importing torch takes 2-6 s here: it would not pay, and a thread still importing it
                # when the process exits keeps the process alive past the time limit.
                box["stats"] = {"rl": f"not loaded: less than {MIN_LOAD_BUDGET_S:g} s left"}
                return
            self._start_loading().join(timeout=max(0.0, budget.remaining() - RESERVE_S))
            if self._load_error is not None:
                raise RuntimeError(f"model load: {self._load_error!r}")
            if self._loaded is None or box["stop"].is_set():
                box["stats"] = {"rl": "the model was still loading when the search ended"}
                return
            box["busy"] = True
            box["stats"] = {"model_ready_s": time.perf_counter() - t0}
            self._propose(ci, budget, seed, box)
        except Exception as exc:
            logger.exception("hybrid: proposals failed on %s", ci.instance.name)
            box["error"] = f"proposals: {exc!r}"

    def _pick(self, strategy: str, ci, best: _Best, pref, size: int, rng) -> list[int]:
        m = ci.num_agvs
        chosen: list[int] = []
        agv_of = np.full(ci.num_tasks, -1)
        for a, r in enumerate(best.routes):
            agv_of[list(r)] = a
        if strategy == "confidence" and pref is not None and ci.num_tasks:
            conf = pref[np.arange(ci.num_tasks), agv_of]
            j = int(np.argmin(conf + 1e-9 * rng.random(ci.num_tasks)))
            chosen.append(int(agv_of[j]))
            other = np.argsort(-pref[j], kind="stable")
            chosen.extend(int(b) for b in other if int(b) != chosen[0])
            chosen = chosen[:min(size, 2)]
        elif strategy == "latest":
            finish = np.asarray(best.ev.agv_finish, dtype=float)
            chosen = [int(np.argmax(finish))]
            low = int(np.argmin(finish))
            if low != chosen[0] and size > 1:
                chosen.append(low)
        rest = [a for a in rng.permutation(m).tolist() if a not in chosen]
        chosen.extend(rest[:size - len(chosen)])
        return sorted(chosen)

    def _lns_move(self, ci, agvs: list[int], best: _Best, time_s: float, budget: Budget, seed: int,
                  strategy: str):
        from solvers.cpsat import CpSatSolver

        full = len(agvs) == ci.num_agvs
        # Free each chosen AGV's last tasks, at most FREE_MAX_TASKS in all (CP-SAT's route model proves
        # such sub-instances quickly; its warm start is the rule, not our plan): the rest of each
        # route is a fixed prefix, and the AGV starts where and when that prefix ends.
        keep = {a: 0 if full else max(0, len(best.routes[a]) - -(-FREE_MAX_TASKS // len(agvs))) for a in agvs}
        tasks = sorted(j for a in agvs for j in best.routes[a][keep[a]:])
        if not tasks or time_s <= 0:
            return 0.0, None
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
        sub = ci if full else sub_instance(ci, agvs, tasks, starts)
        sub_budget = Budget(time_limit_s=time_s, deadline=time.monotonic() + time_s, workers=budget.workers,
                            deterministic=budget.deterministic)
        sol = CpSatSolver().solve(sub, sub_budget, seed=seed)
        if sol.routes is None:
            return 0.0, sol
        routes = list(best.routes)
        if full:
            routes = [tuple(r) for r in sol.routes]
        else:
            for i, a in enumerate(agvs):
                routes[a] = tuple(best.routes[a][:keep[a]]) + tuple(tasks[k] for k in sol.routes[i])
        before = best.ev.objective
        if best.offer(ci, routes, f"lns:{strategy}"):
            return before - best.ev.objective, sol
        return 0.0, sol

    def _propose(self, ci, budget: Budget, seed: int, box: dict) -> None:
        import torch

        from rl.decode import decode
        from rl.repair_qp import repair_allocation, routes_from_allocation

        # One thread: CP-SAT runs beside it, and more threads on a loaded 2-core machine made a
        # 50-task greedy rollout 50x slower (4 s instead of 0.08 s).
        torch.set_num_threads(1)
        agent, args = self._loaded
        cfg = args.env_config()
        deadline = time.monotonic() + max(0.0, budget.remaining() - RESERVE_S)
        runs = decode(agent, [ci], cfg, greedy=True, samples=0, seed=seed, deadline=deadline)
        if self.samples and time.monotonic() < deadline and not box["stop"].is_set():
            # One instance copy per sample, so each Decoded holds one sampled rollout (one batch).
            runs += decode(agent, [ci] * self.samples, cfg, greedy=False, samples=1, seed=seed, deadline=deadline)
        done = [d for d in runs if d.routes is not None]
        rl_stats = {"rollouts": len(runs), "finished": len(done), "greedy_objective": runs[0].greedy_objective}
        box["stats"]["rl"] = rl_stats
        if not done:
            return
        n, m = ci.num_tasks, ci.num_agvs
        freq = np.zeros((n, m))
        for d in done:
            for a, r in enumerate(d.routes):
                freq[list(r), a] += 1.0
        pref = freq / len(done)
        top = min(done, key=lambda d: d.objective)
        rl_stats["best_objective"] = top.objective
        candidates = [(d.routes, "rl") for d in done]
        box["pref"], box["candidates"] = pref, candidates
        if budget.remaining() <= RESERVE_S or box["stop"].is_set():
            return
        qp = repair_allocation(ci, pref)
        key = np.asarray(evaluate(ci, top.routes).completion, dtype=float)
        qp_routes = routes_from_allocation(qp.allocation, key, m)
        candidates.append((qp_routes, "qp"))
        box["stats"]["qp"] = {"status": qp.status, "objective": evaluate(ci, qp_routes).objective,
                              "balance_slack": float(qp.balance_slack.sum()), "due_slack": float(qp.due_slack.sum()),
                              "changed_tasks": int(np.sum(qp.allocation != pref.argmax(axis=1)))}
