"""Evaluator-driven local search with iterated perturbation (the ``ls`` solver).

:func:`improve` takes any plan (``routes[a]`` = task indices of AGV ``a`` in
order; tasks in no route are unserved) and improves it until a deadline.
Every neighbour is scored by :func:`hybrid_sched.batch_eval.batch_evaluate`
(the batched twin of :func:`hybrid_sched.evaluator.evaluate`, held equal to it
by its tests), a whole batch of neighbours per numpy call; nothing here
re-derives the objective.

Plans are ranked by :func:`hybrid_sched.evaluator.plan_key`, the one ranking
rule of the project: the key ``(number of violations, objective)``: the
number of violations is the length of the evaluator's ``violations`` (hard
balance, hard deadlines, unserved tasks), so a valid plan is never replaced
by an invalid one, and an invalid plan may be traded for one with fewer
violations even at a higher objective. The plan returned is never worse than
the input under that key; for a valid input its objective is never higher.

Moves (``stats["tried_<move>"]`` / ``stats["improved_<move>"]``)
    ``relocate``
        one task to another position of any AGV (its own, another, an empty
        one); an unserved task into any route.
    ``swap``
        two tasks exchange their places (same or different AGVs).
    ``two_opt_star``
        the tails of two routes are exchanged.
    ``or_opt``
        a block of 2 or 3 consecutive tasks moves elsewhere, possibly reversed.
    ``reverse``
        a segment of one route is reversed.

Neighbourhoods
    Small instances (the whole neighbourhood at most :data:`ENUMERATE_MAX`
    moves) enumerate every move of every kind each pass, shuffled, in
    batches; the first batch that holds an improving move applies the best
    of that batch. Larger instances use granular neighbourhoods: for each
    task ``t`` its ``k`` nearest successors (``dist[delivery[t], pickup[u]]``)
    and predecessors, and each batch is a random sample of moves that put
    ``t`` next to one of them (tasks that are late or on the makespan AGV are
    drawn more often). From a batch several improving moves that touch
    disjoint routes are combined when the combination scores better.

Local optima and perturbation (iterated local search)
    A full pass without improvement (or :attr:`LocalSearch.stall_factor`
    times the granular neighbourhood size of sampled moves) is a local
    optimum. The search then perturbs: a ruin-and-recreate of a few related
    tasks (a random task and its nearest neighbours, reinserted one by one
    at the cheapest position among those scored) or a few random
    relocations, and continues. A new local optimum replaces the current one
    when its objective is within ``(1 + accept_eps)`` of the best (same
    number of violations), else the search goes back to the best; the best
    plan found is kept. Which perturbation and how large (``perturb``):
    ``"random"`` draws them (ruins 80 %: strings or a seed and its nearest
    neighbours, half each; a size uniform in 2 .. the cap; else 2-4 random
    relocations); ``"thompson"`` samples an arm of :data:`PERTURB_ARMS`
    (kind x size half) by Thompson sampling (:class:`solvers.guidance.Thompson`)
    on the reward "per cent of the objective the next local optimum gains
    over the one before the perturbation, per thousand plans scored" (a
    count, not a clock: the same seed and cap give the same plan).

Time and determinism
    The deadline is checked before every batch, and a batch is shrunk so
    that its predicted cost (a model ``c0 + c1 * B`` fitted to the batches
    already timed) ends before it. ``max_iters`` caps the number of scored
    batches; the batch sizes depend only on the instance (not on the clock)
    until the deadline is near, so the same seed and a cap reached before
    the deadline give the same plan.
"""

from __future__ import annotations

import logging
import math
import time
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hybrid_sched.batch_eval import batch_evaluate, plan_keys
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import is_better
from hybrid_sched.solution import Solution, build_solution
from solvers.base import Budget
from solvers.guidance import Arm, Thompson

log = logging.getLogger(__name__)

_now = time.monotonic
"""The clock of the deadline checks (a module attribute so that tests can replace it)."""

_GRANULAR_CACHE: dict[str, tuple] = {}
"""The granular neighbour lists of the last instance, for callers (the hybrid) that call :func:`improve` often."""

ENUMERATE_MAX = 4000
"""Largest full neighbourhood (moves of every kind) enumerated each pass."""

MOVES = ("relocate", "swap", "two_opt_star", "or_opt", "reverse")
PERTURBATIONS = ("random", "thompson")
"""How :meth:`LocalSearch._perturb` picks a perturbation (see the module docstring)."""
PERTURB_ARMS = tuple(Arm(kind, 0, half) for kind in ("strings", "ring") for half in (0, 1)) + (Arm("relocate", 0, 0),)
"""Arms of ``perturb="thompson"``: a ruin of strings or of a seed's neighbours, with a size in the lower (0) or
upper (1) half of 2 .. the cap, or a few random relocations."""
_REL, _SWP, _TWO, _ORO, _REV = range(5)

Routes = tuple[tuple[int, ...], ...]


class LocalSearch:
    """The search state of one :func:`improve` call (see the module docstring).

    Parameters
    ----------
    ci
        The compiled instance.
    routes
        The starting plan.
    deadline
        ``time.monotonic()`` value by which the search returns.
    rng
        Source of randomness.
    stats
        Dict updated with counters (moves tried and improving per kind,
        batches, evaluations, perturbations, improvements of the best).
    max_iters
        Cap on scored batches, or None.
    neighbours
        ``k`` of the granular neighbourhoods.
    accept_eps
        Acceptance of a new local optimum: within ``(1 + accept_eps)`` of the best.
    stall_factor
        Sampled moves without improvement, in units of the granular
        neighbourhood size, that count as a local optimum.
    ruin_share, ruin_max
        A ruin removes between 2 and ``min(ruin_share * n, ruin_max)`` tasks (at least 3).
    shift_share
        Shares of sampled relocations to a random position of a random route,
        and by 1 to 3 places along the task's own route (the others: to the
        front of a random route (0.1), or next to a granular neighbour).
    kick_every
        Every ``kick_every`` local optima without a new best, the ruin removes
        ``min(0.8 n, 2 ruin_max)`` tasks.
    stall_optima
        The search ends (``stats["stop_reason"] = "stall"``) after this many
        local optima in a row without a new best: nothing is left to do, so a
        huge time limit does not keep it running. None: ``max(100, 20 n m)``
        (n tasks, m AGVs; more than a run of seconds reaches beyond a few
        tasks); 0: never.
    string_share
        Share of the ruins that remove strings of consecutive tasks (the
        others remove a task and its nearest neighbours).
    time_weight
        Weight of the difference of due times (release times without one)
        in the granular distance, in units of the mean AGV speed.
    move_mix
        Shares of relocate, swap, 2-opt*, or-opt and reverse among sampled moves.
    adaptive_batch, batch_size
        Sampled batches sized by :meth:`_sample_size` (else always the
        largest); the largest batch (default by instance size: 512 up to 30
        tasks, 256 up to 100, 128 up to 300, else 64).
    perturb
        One of :data:`PERTURBATIONS`: how a perturbation and its size are chosen.
    stop
        Optional callable checked before every batch: when it returns True the search ends (and returns its
        best), as at the deadline. Another thread's proof ends a search this way.
    on_best
        Optional callable given each new best plan (routes of the AGVs), so that another thread can read it.
    """

    def __init__(self, ci: CompiledInstance, routes: Sequence[Sequence[int]], deadline: float,
                 rng: np.random.Generator, *, stats: dict[str, Any] | None = None,
                 max_iters: int | None = None, neighbours: int = 12, accept_eps: float = 0.01,
                 stall_factor: float = 1.0, ruin_share: float = 0.5, ruin_max: int = 12, string_share: float = 0.5,
                 kick_every: int = 25, stall_optima: int | None = None,
                 shift_share: tuple[float, float] = (0.15, 0.15),
                 adaptive_batch: bool = True, time_weight: float = 0.0,
                 move_mix: Sequence[float] = (0.5, 0.2, 0.15, 0.12, 0.03), batch_size: int | None = None,
                 perturb: str = "random", stop: Callable[[], bool] | None = None,
                 on_best: Callable[[Routes], None] | None = None) -> None:
        self.ci = ci
        self.stop, self.on_best = stop, on_best
        self.n, self.m = ci.num_tasks, ci.num_agvs
        self.deadline = deadline
        self.rng = rng
        self.stats = stats if stats is not None else {}
        self.max_iters = max_iters
        self.accept_eps = accept_eps
        self.stall_factor = stall_factor
        self.ruin_share = ruin_share
        self.ruin_max = ruin_max
        self.string_share = string_share
        self.kick_every = kick_every
        self.stall_optima = max(100, 20 * self.n * self.m) if stall_optima is None else int(stall_optima)
        self.shift_share = shift_share
        self.adaptive_batch = adaptive_batch
        self.time_weight = time_weight
        self.mix = np.cumsum(np.asarray(move_mix, dtype=float) / float(np.sum(move_mix))).tolist()
        if perturb not in PERTURBATIONS:
            raise ValueError(f"perturb: expected one of {PERTURBATIONS}, got {perturb!r}")
        self.perturber = Thompson((), ci.num_agvs, arms=PERTURB_ARMS) if perturb == "thompson" else None
        self.last_arm: Arm | None = None
        n, m = self.n, self.m
        if len(routes) != m:
            raise ValueError(f"routes: {len(routes)} routes, expected one per AGV ({m})")
        seen = np.zeros(n, dtype=bool)
        plan: list[list[int]] = []
        for a, r in enumerate(routes):
            route = [int(t) for t in r]
            for t in route:
                if not 0 <= t < n:
                    raise ValueError(f"routes[{a}]: task index {t} out of range")
                if seen[t]:
                    raise ValueError(f"routes[{a}]: task {ci.instance.tasks[t].id!r} appears twice")
                seen[t] = True
            plan.append(route)
        plan.append(np.flatnonzero(~seen).tolist())  # pseudo-route m: the unserved tasks
        self.labels = np.append(np.arange(m), -1)
        self.label_list = self.labels.tolist()
        self.due = np.asarray(ci.due, dtype=float)
        self.k = max(1, min(neighbours, n - 1))
        self.succ_nn: list[list[int]] = []
        self.pred_nn: list[list[int]] = []
        self.iters = 0
        self.since_best = 0  # local optima since the best last improved
        self.focus: list[int] = []  # tasks that sampled moves favour (those of the last ruin)
        self.p_imp = 0.05  # running share of improving moves among those scored
        self.c0: float | None = None  # seconds of a batch of one plan
        self.c1: float | None = None  # seconds per extra plan
        self.batch_size = batch_size or (512 if n <= 30 else 256 if n <= 100 else 128 if n <= 300 else 64)
        for name in MOVES:
            self.stats.setdefault(f"tried_{name}", 0)
            self.stats.setdefault(f"improved_{name}", 0)
        for name in ("batches", "evaluations", "perturbations", "improvements", "local_optima"):
            self.stats.setdefault(name, 0)
        self.input_plan = plan
        self.cur = [list(r) for r in plan]
        self.cur_key = (math.inf, math.inf)
        self.best = [list(r) for r in plan]
        self.best_key = (math.inf, math.inf)

    # -- neighbourhoods ------------------------------------------------------

    def _granular(self) -> None:
        """The ``k`` nearest successors and predecessors of every task (cached for the last instance)."""
        ci, n, k = self.ci, self.n, self.k
        key = (id(ci), n, k, self.time_weight)
        hit = _GRANULAR_CACHE.get("last")
        if hit is not None and hit[0] == key and hit[1]() is ci:
            self.succ_nn, self.pred_nn = hit[2], hit[3]
            return
        if n < 2:
            self.succ_nn, self.pred_nn = [[] for _ in range(n)], [[] for _ in range(n)]
            return
        link = ci.dist[ci.delivery[:, None], ci.pickup[None, :]].astype(float)  # link[t, u]: t then u
        if self.time_weight > 0:
            # Tasks due (else released) close in time are closer neighbours; one
            # time unit counts as the distance the mean AGV covers in it.
            due = np.asarray(ci.due, dtype=float)
            when = np.where(np.isfinite(due), due, np.asarray(ci.release, dtype=float))
            link = link + self.time_weight * float(np.mean(ci.speed)) * np.abs(when[None, :] - when[:, None])
        np.fill_diagonal(link, np.inf)
        if k < n - 1:
            succ = np.argpartition(link, k - 1, axis=1)[:, :k]
            pred = np.argpartition(link.T, k - 1, axis=1)[:, :k]
        else:
            succ = np.argsort(link, axis=1)[:, :k]
            pred = np.argsort(link.T, axis=1)[:, :k]
        self.succ_nn, self.pred_nn = succ.tolist(), pred.tolist()
        try:
            _GRANULAR_CACHE["last"] = (key, weakref.ref(ci), self.succ_nn, self.pred_nn)
        except TypeError:  # an instance object without weak references: no cache
            pass

    def _index(self) -> None:
        """Route and position of every task in the current plan."""
        self.route_of = [0] * self.n
        self.idx_of = [0] * self.n
        for a, r in enumerate(self.cur):
            for i, t in enumerate(r):
                self.route_of[t] = a
                self.idx_of[t] = i
        # The current plan as one giant tour (routes in AGV order, the unserved
        # last) and the tour positions each route occupies in it.
        self.base_order = np.fromiter((t for r in self.cur for t in r), dtype=np.int64, count=self.n)
        self.base_agv = np.repeat(self.labels, [len(r) for r in self.cur])
        self.seg: list[list[int]] = []
        at = 0
        for r in self.cur:
            self.seg.append(list(range(at, at + len(r))))
            at += len(r)

    # -- scoring ---------------------------------------------------------------

    def _time_left(self) -> float:
        return self.deadline - _now()

    def _capacity(self, wanted: int) -> int:
        """How many plans the next batch may hold (0: stop)."""
        if self.max_iters is not None and self.iters >= self.max_iters:
            return 0
        if self.stop is not None and self.stop():
            return 0
        left = self._time_left()
        if left <= 0:
            return 0
        if self.c0 is None:
            return wanted
        c1 = self.c1 if self.c1 is not None else self.c0 / 10
        if left < self.c0 + c1:
            return 0
        return int(max(1, min(wanted, (left - self.c0) / c1)))

    def _score(self, plans: list[dict[int, list[int]]]) -> tuple[np.ndarray, np.ndarray, Any]:
        """(violations, objectives, BatchEvaluation) of the current plan with each change applied."""
        t0 = _now()
        B = len(plans)
        # A neighbour changes a few routes and keeps their total size, so its
        # tour is the current one with the tasks of those routes rewritten into
        # the positions they occupy (each route's tasks stay in order, and the
        # evaluator reads a route's order from the tour order alone).
        order = np.repeat(self.base_order[None, :], B, axis=0)
        agv = np.repeat(self.base_agv[None, :], B, axis=0)
        rows: list[int] = []
        cols: list[int] = []
        vals: list[int] = []
        labs: list[int] = []
        seg, labels = self.seg, self.label_list
        for b, ch in enumerate(plans):
            k = len(cols)
            for a in sorted(ch):  # the positions of the routes in increasing order
                r = ch[a]
                cols += seg[a]
                vals += r
                labs += [labels[a]] * len(r)
            if len(vals) != len(cols):
                raise ValueError("a neighbour changed the number of tasks of the routes it rewrites")
            rows += [b] * (len(cols) - k)
        if rows:
            order[rows, cols] = vals
            agv[rows, cols] = labs
        ev = batch_evaluate(self.ci, order, agv)
        dt = _now() - t0
        self.iters += 1
        self.stats["batches"] += 1
        self.stats["evaluations"] += B
        if self.c0 is None:
            self.c0 = dt
        elif B > 1:
            est = max((dt - self.c0) / (B - 1), 1e-7)
            self.c1 = est if self.c1 is None else max(0.5 * self.c1 + 0.5 * est, 0.5 * est)
        else:
            self.c0 = 0.5 * self.c0 + 0.5 * dt
        return ev.num_violations, ev.objective, ev

    @staticmethod
    def _better(key: tuple[float, float], than: tuple[float, float]) -> bool:
        return is_better(key, than)  # the one ranking rule (hybrid_sched.evaluator.plan_key)

    def _set_current(self, plan: list[list[int]], key: tuple[float, float], ev: Any, b: int) -> None:
        self.cur = plan
        self.cur_key = key
        self._index()
        # Drawing weights for the source task of sampled moves: late tasks and
        # the tasks of the AGV that finishes last are drawn more often.
        n = self.n
        w = np.full(n, 1.0 / max(n, 1))
        comp = ev.completion[b]
        late = np.where(np.isfinite(self.due) & np.isfinite(comp),
                        np.nan_to_num(comp) - np.where(np.isfinite(self.due), self.due, 0.0), 0.0)
        late = np.maximum(late, 0.0)
        if late.sum() > 0:
            w = w + late / late.sum()
        crit = self.cur[int(np.argmax(ev.agv_finish[b]))] if self.m else []
        if crit:
            w[crit] += 0.5 / len(crit)
        if self.cur[self.m]:
            w[self.cur[self.m]] += 1.0 / len(self.cur[self.m])
        self.draw_p = w / w.sum()

    def _apply(self, changes: dict[int, list[int]]) -> list[list[int]]:
        plan = list(self.cur)
        for a, r in changes.items():
            plan[a] = r
        return plan

    # -- moves -------------------------------------------------------------

    def _changes(self, mv: tuple) -> dict[int, list[int]] | None:
        R = self.cur
        kind = mv[0]
        if kind == _REL:
            _, a, i, b, p = mv
            A = R[a]
            t = A[i]
            rest = A[:i] + A[i + 1:]
            if a == b:
                if p == i:
                    return None
                rest.insert(p, t)
                return {a: rest}
            B = R[b][:p] + [t] + R[b][p:]
            return {a: rest, b: B}
        if kind == _SWP:
            _, a, i, b, j = mv
            if a == b:
                if i == j:
                    return None
                A = R[a][:]
                A[i], A[j] = A[j], A[i]
                return {a: A}
            A, B = R[a][:], R[b][:]
            A[i], B[j] = R[b][j], R[a][i]
            return {a: A, b: B}
        if kind == _TWO:
            _, a, i, b, j = mv
            A, B = R[a], R[b]
            if a == b or (i == len(A) and j == len(B)):
                return None
            return {a: A[:i] + B[j:], b: B[:j] + A[i:]}
        if kind == _ORO:
            _, a, i, L, b, p, rev = mv
            A = R[a]
            blk = A[i:i + L]
            if len(blk) < L:
                return None
            if rev:
                blk = blk[::-1]
            rest = A[:i] + A[i + L:]
            if a == b:
                if p == i and not rev:
                    return None
                return {a: rest[:p] + blk + rest[p:]}
            return {a: rest, b: R[b][:p] + blk + R[b][p:]}
        _, a, i, j = mv  # _REV
        A = R[a]
        if j - i < 1:
            return None
        return {a: A[:i] + A[i:j + 1][::-1] + A[j + 1:]}

    def _enumerate(self) -> list[tuple]:
        R, m = self.cur, self.m
        out: list[tuple] = []
        for a in range(m + 1):
            A = R[a]
            for i in range(len(A)):
                for b in range(m):
                    for p in range(len(R[b]) + (0 if a == b else 1)):
                        if a == b and p == i:
                            continue
                        out.append((_REL, a, i, b, p))
        served = [(a, i) for a in range(m) for i in range(len(R[a]))]
        for x in range(len(served)):
            for y in range(x + 1, len(served)):
                out.append((_SWP, *served[x], *served[y]))
        for a in range(m):
            for b in range(a + 1, m):
                for i in range(len(R[a]) + 1):
                    for j in range(len(R[b]) + 1):
                        if not (i == len(R[a]) and j == len(R[b])):
                            out.append((_TWO, a, i, b, j))
        for L in (2, 3):
            for a in range(m):
                A = R[a]
                for i in range(len(A) - L + 1):
                    for b in range(m):
                        for p in range(len(R[b]) + (1 - L if a == b else 1)):
                            for rev in (False, True):
                                if a == b and p == i and not rev:
                                    continue
                                out.append((_ORO, a, i, L, b, p, rev))
        for a in range(m):
            for i in range(len(R[a])):
                for j in range(i + 2, len(R[a])):
                    out.append((_REV, a, i, j))
        return out

    def _neighbourhood_size(self) -> int:
        """Moves of every kind on the current plan (for the enumerate-or-sample choice)."""
        n, m = self.n, self.m
        return n * (n + m) * 5 + n * n // 2 + m * m * (n // max(m, 1) + 1) ** 2 // 2

    def _sample(self, count: int) -> list[tuple]:
        """Random granular moves around tasks drawn with :attr:`draw_p`."""
        rng, R, m = self.rng, self.cur, self.m
        route_of, idx_of = self.route_of, self.idx_of
        src = rng.choice(self.n, size=count, p=self.draw_p)
        if self.focus:  # after a ruin: half of the moves start at a reinserted task or a neighbour of one
            near = rng.random(count) < 0.5
            src[near] = np.asarray(self.focus)[rng.integers(0, len(self.focus), size=int(near.sum()))]
        src = src.tolist()
        kinds = rng.random(count).tolist()
        picks = rng.integers(0, self.k, size=count).tolist()
        coins = rng.random(count).tolist()
        out: list[tuple] = []
        for t, r, q, c in zip(src, kinds, picks, coins):
            a, i = route_of[t], idx_of[t]
            if a == m or r < self.mix[0]:  # relocate
                if c < 0.1:  # to the front of a random AGV (empty ones included)
                    b = int(rng.integers(m))
                    out.append((_REL, a, i, b, 0 if a != b or i != 0 else min(1, len(R[b]) - 1)))
                    continue
                lo, hi = 0.1 + self.shift_share[0], 0.1 + sum(self.shift_share)
                if c < hi and (a == m or c < lo):  # anywhere (an unserved task: into a random route)
                    b = int(rng.integers(m))
                    j = int(rng.integers(len(R[b]) + (0 if a == b else 1)))
                    out.append((_REL, a, i, b, j))
                    continue
                if c < hi:  # a short shift along its own route (earlier or later by 1..3)
                    j = i + (q % 3 + 1) * (1 if q % 2 else -1)
                    if 0 <= j < len(R[a]):
                        out.append((_REL, a, i, a, j))
                    continue
                if c < 0.65:
                    u = self.pred_nn[t][q]  # t right after u
                    b, j = route_of[u], idx_of[u] + 1
                else:
                    u = self.succ_nn[t][q]  # t right before u
                    b, j = route_of[u], idx_of[u]
                if b == m:
                    b = int(rng.integers(m))
                    j = int(rng.integers(len(R[b]) + 1))
                if a == b and j > i:
                    j -= 1
                out.append((_REL, a, i, b, j))
                continue
            u = (self.pred_nn if c < 0.5 else self.succ_nn)[t][q]
            b, j = route_of[u], idx_of[u]
            if b == m:
                continue
            if r < self.mix[1]:  # swap
                out.append((_SWP, a, i, b, j))
            elif r < self.mix[2]:  # 2-opt*: t's tail follows... t then u
                if a != b:
                    if c < 0.5:
                        out.append((_TWO, a, idx_of[t] + 1, b, j))  # ... t | u ...
                    else:
                        out.append((_TWO, a, i, b, j + 1))  # ... u | t ...
            elif r < self.mix[3]:  # or-opt of the block starting (or ending) at t
                L = 2 if c < 0.6 else 3
                A = R[a]
                start = i if (c * 10) % 1 < 0.5 else i - L + 1
                if start < 0 or start + L > len(A):
                    continue
                if a == b:
                    if start <= j < start + L:
                        continue
                    p = j + 1 if j < start else j + 1 - L
                else:
                    p = j + (1 if q % 2 else 0)
                out.append((_ORO, a, start, L, b, p, bool(q % 3 == 0)))
            else:  # reverse between t and u on one route
                if a == b and abs(i - j) >= 2:
                    out.append((_REV, a, min(i, j), max(i, j)))
        return out

    # -- the search ----------------------------------------------------------

    def _step(self, moves: list[tuple]) -> bool:
        """Score ``moves`` on the current plan; apply the best improvement (or a better combination)."""
        cands: list[dict[int, list[int]]] = []
        kinds: list[int] = []
        for mv in moves:
            ch = self._changes(mv)
            if ch is not None:
                cands.append(ch)
                kinds.append(mv[0])
        if not cands:
            return False
        _, _, ev = self._score(cands)
        for kd in kinds:
            self.stats[f"tried_{MOVES[kd]}"] += 1
        keys = plan_keys(ev)
        good = [b for b in range(len(cands)) if self._better(keys[b], self.cur_key)]
        self.p_imp = 0.7 * self.p_imp + 0.3 * len(good) / len(cands)
        if not good:
            return False
        good.sort(key=lambda b: keys[b])
        first = good[0]
        self.stats[f"improved_{MOVES[kinds[first]]}"] += 1
        chosen = [first]
        touched = set(cands[first])
        for b in good[1:]:
            if len(chosen) >= 16:
                break
            if touched.isdisjoint(cands[b]):
                chosen.append(b)
                touched |= set(cands[b])
        if len(chosen) > 1 and self._capacity(len(chosen) - 1) >= len(chosen) - 1:
            combos = []
            merged: dict[int, list[int]] = dict(cands[first])
            for b in chosen[1:]:
                merged = {**merged, **cands[b]}
                combos.append(merged)
            _, _, cev = self._score(combos)
            ckeys = plan_keys(cev)
            c = min(range(len(combos)), key=lambda x: ckeys[x])
            if self._better(ckeys[c], keys[first]):
                for b in chosen[1:c + 2]:
                    self.stats[f"improved_{MOVES[kinds[b]]}"] += 1
                self._set_current(self._apply(combos[c]), ckeys[c], cev, c)
                return True
        self._set_current(self._apply(cands[first]), keys[first], ev, first)
        return True

    def _sample_size(self) -> int:
        """Batch size of sampled moves that maximises improvements per second.

        With a share ``p`` of improving moves (a running mean) and a batch cost
        ``r + B`` (``r``: the fixed cost of a batch in units of one plan, a
        fixed model of :func:`batch_evaluate` measured at n = 50 and 1000, not
        the clock, so that capped runs are reproducible), the rate is
        ``E / (r + B)`` where ``E``, the improvements a batch applies, is the
        larger of ``1 - (1 - p)^B`` (at least one) and ``min(p B, m / 4, 16)``
        (several on disjoint routes, combined).
        """
        if not self.adaptive_batch:
            return self.batch_size
        n, p = self.n, min(max(self.p_imp, 1e-4), 0.9)
        r = 13.0 * n / (0.26 * n + 30.0)
        sizes = [s for s in (8, 16, 32, 64, 128, 256, 512) if s <= self.batch_size] or [self.batch_size]
        combine = max(1.0, min(self.m / 4.0, 16.0))  # improving moves on disjoint routes that one batch can apply
        return max(sizes, key=lambda b: max(1.0 - (1.0 - p) ** b, min(p * b, combine)) / (r + b))

    def _descend(self) -> None:
        """Local search from the current plan until a local optimum, the deadline or the cap."""
        enumerate_all = self._neighbourhood_size() <= ENUMERATE_MAX
        stall, stall_limit = 0, int(self.stall_factor * self.n * self.k * 2) + 200
        while True:
            if enumerate_all:
                moves = self._enumerate()
                order = self.rng.permutation(len(moves))
                improved = False
                for s in range(0, len(moves), self.batch_size):
                    cap = self._capacity(self.batch_size)
                    if cap == 0:
                        return
                    chunk = [moves[x] for x in order[s:s + cap]]
                    if self._step(chunk):
                        improved = True
                        break
                    if cap < self.batch_size:
                        return
                if not improved:
                    return
            else:
                cap = self._capacity(self._sample_size())
                if cap == 0:
                    return
                moves = self._sample(cap)
                if self._step(moves):
                    stall = 0
                else:
                    stall += len(moves)
                    if stall >= stall_limit:
                        return
            self._note_best()

    def _note_best(self) -> None:
        if self._better(self.cur_key, self.best_key):
            self.since_best = 0
            self.best = [list(r) for r in self.cur]
            self.best_key = self.cur_key
            self.stats["improvements"] += 1
            if self.on_best is not None:
                self.on_best(self._result(self.best))

    def _perturb(self) -> bool:
        """Ruin and recreate (related tasks or strings around a seed task), or a few random relocations."""
        rng, n, m = self.rng, self.n, self.m
        self.stats["perturbations"] += 1
        served = [t for t in range(n) if self.route_of[t] < m]
        if not served:
            return False
        cap = max(3, min(int(n * self.ruin_share), self.ruin_max))
        if self.perturber is None:
            u = rng.random()
            kind = "strings" if u < 0.8 * self.string_share else "ring" if u < 0.8 else "relocate"
            size = int(rng.integers(2, cap + 1)) if kind != "relocate" else 0
        else:
            arm = self.last_arm = self.perturber.choose(None, rng)
            kind, mid = arm.strategy, (2 + cap) // 2
            size = int(rng.integers(2, mid + 1) if arm.free == 0 else rng.integers(mid, cap + 1))
        if kind != "relocate":
            if self.since_best and self.since_best % self.kick_every == 0:
                size = max(size, min(n, 2 * self.ruin_max, max(3, int(0.8 * n))))  # a kick out of a deep basin
            if rng.random() < 0.5:  # late tasks and the last AGV's tasks are drawn more often
                seed = int(rng.choice(n, p=self.draw_p))
                if self.route_of[seed] == m:
                    seed = served[int(rng.integers(len(served)))]
            else:
                seed = served[int(rng.integers(len(served)))]
            near = self.succ_nn[seed] + self.pred_nn[seed]
            if kind == "ring":  # the seed and its nearest neighbours
                ring = [seed] + [v for v in near if self.route_of[v] < m]
                removed = list(dict.fromkeys(ring))[:size]
            else:  # strings (consecutive tasks) of the routes around the seed
                removed = self._strings(seed, near, size)
            gone = set(removed)
            plan = [[t for t in r if t not in gone] for r in self.cur[:m]] + [self.cur[m] + removed]
            rng.shuffle(removed)
            self.focus = list(dict.fromkeys(
                removed + [v for t in removed for v in self.succ_nn[t][:3] + self.pred_nn[t][:3]]))
            return self._recreate(plan, removed)
        for _ in range(int(rng.integers(2, 5))):
            served = [a for a in range(m) if self.cur[a]]
            if not served:
                break
            a = served[int(rng.integers(len(served)))]
            i = int(rng.integers(len(self.cur[a])))
            b = int(rng.integers(m))
            p = int(rng.integers(len(self.cur[b]) + (0 if a == b else 1)))
            ch = self._changes((_REL, a, i, b, p))
            if ch is not None:
                self.cur = self._apply(ch)
                self._index()
        cap = self._capacity(1)
        if cap == 0:
            return False
        nv, obj, ev = self._score([{}])
        self._set_current(self.cur, (int(nv[0]), float(obj[0])), ev, 0)
        return True

    def _strings(self, seed: int, near: list[int], size: int) -> list[int]:
        """About ``size`` tasks: a string of consecutive tasks around the seed and each near task, one per route."""
        rng, m = self.rng, self.m
        removed: list[int] = []
        hit: set[int] = set()
        order = [near[x] for x in rng.permutation(len(near)).tolist()]
        for v in [seed] + order:
            a = self.route_of[v]
            if a == m or a in hit:
                continue
            hit.add(a)
            route = self.cur[a]
            length = int(rng.integers(1, min(len(route), max(1, size - len(removed))) + 1))
            i = self.idx_of[v]
            start = min(max(0, i - int(rng.integers(length))), len(route) - length)
            removed += route[start:start + length]
            if len(removed) >= size:
                break
        return removed

    def _recreate(self, plan: list[list[int]], removed: list[int]) -> bool:
        """Cheapest insertion of ``removed`` (in order, now in the unserved pseudo-route) into ``plan``.

        Each task's insertion positions are scored in one batch: every position
        on small instances, else those next to its granular neighbours and the
        front of every route.
        """
        m = self.m
        self.cur = plan
        self._index()
        ev, key, row = None, None, 0
        for t in removed:
            if self.n <= 120:
                positions = [(b, p) for b in range(m) for p in range(len(self.cur[b]) + 1)]
            else:
                route_of, idx_of = self.route_of, self.idx_of
                positions = [(route_of[u], idx_of[u] + 1) for u in self.pred_nn[t] if route_of[u] < m]
                positions += [(route_of[u], idx_of[u]) for u in self.succ_nn[t] if route_of[u] < m]
                positions += [(b, 0) for b in range(m)]
                positions = list(dict.fromkeys(positions))
            cap = self._capacity(len(positions))
            if cap == 0:
                break
            if cap < len(positions):
                pick = np.sort(self.rng.choice(len(positions), cap, replace=False)).tolist()
                positions = [positions[x] for x in pick]
            unserved = [x for x in self.cur[m] if x != t]
            cands = [{b: self.cur[b][:p] + [t] + self.cur[b][p:], m: unserved} for b, p in positions]
            _, _, ev = self._score(cands)
            keys = plan_keys(ev)
            row = min(range(len(cands)), key=lambda x: keys[x])
            key = keys[row]
            self.cur = self._apply(cands[row])
            self._index()
        if ev is None or set(removed) & set(self.cur[m]):
            return False  # stopped half-way: the best plan is kept apart
        self._set_current(self.cur, key, ev, row)  # type: ignore[arg-type]
        return True

    def run(self) -> Routes:
        """Search until the deadline or the cap; the best plan (never worse than the input)."""
        t0 = time.perf_counter()
        # Before anything costly: no time (the first batch costs about
        # 13 us per task) or no iteration left gives the input as it is.
        if self._capacity(1) == 0 or self._time_left() < 1.3e-5 * self.n:
            return self._result(self.input_plan)
        self._granular()
        self._index()
        nv, obj, ev = self._score([{}])
        self._set_current(self.cur, (int(nv[0]), float(obj[0])), ev, 0)
        self.best, self.best_key = [list(r) for r in self.cur], self.cur_key
        self.stats["input_objective"] = float(obj[0])
        self.stats["input_violations"] = int(nv[0])
        ref: tuple[tuple[float, float], int] | None = None  # the local optimum before the last perturbation
        while True:
            self._descend()
            self._note_best()
            if self.perturber is not None and ref is not None and self.last_arm is not None:
                self.perturber.update(self.last_arm, self._perturb_reward(*ref))
            if self._capacity(1) == 0:
                break
            self.stats["local_optima"] += 1
            self.since_best += 1
            if self.stall_optima and self.since_best >= self.stall_optima:
                self.stats["stop_reason"] = "stall"
                break
            if self.cur_key[0] > self.best_key[0] or self.cur_key[1] > self.best_key[1] * (1 + self.accept_eps) + 1e-9:
                self._set_current_plan(self.best)
                if self._capacity(1) == 0:
                    break
            ref = (self.cur_key, self.stats["evaluations"])
            self.last_arm = None
            if not self._perturb():
                break
        self.stats["best_objective"] = self.best_key[1]
        self.stats["best_violations"] = self.best_key[0]
        self.stats["search_s"] = time.perf_counter() - t0
        self.stats["batch_cost_ms"] = [round(1e3 * (self.c0 or 0.0), 3), round(1e3 * (self.c1 or 0.0), 4)]
        return self._result(self.best)

    def _perturb_reward(self, key: tuple[float, float], evaluations: int) -> float:
        """Per cent of the objective the local optimum now gains over ``key``, per thousand plans scored since."""
        cost = max(1, self.stats["evaluations"] - evaluations) / 1000.0
        if self.cur_key[0] < key[0]:
            return 100.0 / cost  # fewer violations: as much as a whole objective
        if self.cur_key[0] > key[0] or self.cur_key[1] >= key[1]:
            return 0.0
        return 100.0 * (key[1] - self.cur_key[1]) / max(abs(key[1]), 1e-9) / cost

    def _set_current_plan(self, plan: list[list[int]]) -> None:
        """Go back to ``plan`` (the best), rescoring it for the drawing weights."""
        self.cur = [list(r) for r in plan]
        self._index()
        nv, obj, ev = self._score([{}])
        self._set_current(self.cur, (int(nv[0]), float(obj[0])), ev, 0)

    def _result(self, plan: list[list[int]]) -> Routes:
        return tuple(tuple(r) for r in plan[:self.m])


def improve(ci: CompiledInstance, routes: Sequence[Sequence[int]], deadline: float, rng: np.random.Generator,
            *, stats: dict[str, Any] | None = None, max_iters: int | None = None, **options: Any) -> Routes:
    """Improve a plan by local search until ``deadline`` (anytime).

    Parameters
    ----------
    ci
        The compiled instance.
    routes
        ``routes[a]``: task indices of AGV ``a`` in order; tasks in no route
        are unserved (they may be inserted).
    deadline
        ``time.monotonic()`` value; checked before every batch, and each batch
        is sized to end before it.
    rng
        ``numpy.random.Generator``.
    stats
        Optional dict that receives counters (see :class:`LocalSearch`).
    max_iters
        Optional cap on the number of scored batches (for reproducible runs).
    **options
        Settings of :class:`LocalSearch` (``neighbours``, ``accept_eps``, ``stall_factor``).

    Returns
    -------
    tuple of tuple of int
        The best plan found: its key ``(violations, objective)`` is never
        worse than that of ``routes``.
    """
    return LocalSearch(ci, routes, deadline, rng, stats=stats, max_iters=max_iters, **options).run()


class LocalSearchSolver:
    """Shortest-distance-first rule schedule improved by :func:`improve` until the budget's reserve."""

    name = "ls"

    def __init__(self, reserve_s: float = 0.02, deterministic_iters: int = 2000, **options: Any) -> None:
        self.reserve_s = reserve_s
        self.deterministic_iters = deterministic_iters
        self.options = options

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        from solvers.rule import dispatch_shortest_first, fallback_solution, oversize

        t0 = time.perf_counter()
        too_big = oversize(ci, budget)  # the n x n link matrix and the full distance matrix
        if too_big:
            return fallback_solution(ci, budget, self.name, too_big, seed=seed, t0=t0)
        routes = dispatch_shortest_first(ci, deadline=budget.deadline)
        exec_start = None
        if ci.instance.constraints.conflicts == "avoid":  # conflicts.md: the budget's last part scores plans
            from solvers import executed  # through the executor (imported only here: ls and hybrid start-up)

            budget, exec_start = executed.reserve(ci, routes, budget)
        iters = budget.iterations
        if iters is None and budget.deterministic:
            iters = self.deterministic_iters
        stats: dict[str, Any] = {}
        rng = np.random.default_rng(seed)
        best = improve(ci, routes, budget.deadline - self.reserve_s, rng,  # type: ignore[operator]
                       stats=stats, max_iters=iters, **self.options)
        if iters is not None and stats.get("batches", 0) < iters and budget.expired():
            log.warning("ls: the time limit stopped the search before the iteration cap (%d batches of %d)",
                        stats.get("batches", 0), iters)
        from hybrid_sched.evaluator import evaluate

        execution = None
        if exec_start is not None:
            from solvers import executed

            best, execution = executed.finish(ci, best, exec_start, seed, stats)
        status = "feasible" if evaluate(ci, best).is_valid else "unknown"
        if execution is not None:
            status = None  # NO_PROOF: build_solution judges the execution
        return build_solution(ci, self.name, best, status, runtime_s=time.perf_counter() - t0, seed=seed,
                              stats=stats, execution=execution)
