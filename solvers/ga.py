"""The paper's second baseline: a genetic algorithm on giant-tour chromosomes.

Chromosome
    A giant tour, i.e. a permutation of all ``n`` tasks, plus a split of it
    into ``m`` consecutive pieces by ``m - 1`` sorted cut points in
    ``[0, n]``: AGV ``a`` serves tour positions ``cuts[a - 1] <= i < cuts[a]``
    in tour order (``cuts[-1] = 0``, ``cuts[m - 1] = n``). Every chromosome
    decodes to a full plan (every task served, by exactly one AGV), and every
    plan has exactly one chromosome (the encoding of :mod:`solvers.brute`).

Operators (settings of ``spec/ippo.md`` section 4 as defaults)
    Tournament selection (size 3) on the fitness rank; order crossover (OX,
    Davis) of the tours with probability 0.9, the child's cut points drawn
    cut by cut from either parent and sorted (without crossover the child is
    a copy of the first parent); mutation with probability 0.1 per child, one
    of: swap of two tour positions, insertion (a task moved to another
    position), or a cut point moved to a random position; 2 elites copied
    unchanged. A child that repeats a plan already in the next generation
    is mutated until it is new (``replace_clones``, on by default: without
    it a population of 50 collapses onto copies of one plan within a few
    generations and mutation at 0.1 cannot leave it). The first population
    is the shortest-distance-first rule's plan
    (:func:`solvers.rule.dispatch_shortest_first`) plus random tours with
    random cut points.

Fitness
    The evaluator's objective, computed for the whole population at once by
    :func:`hybrid_sched.batch_eval.batch_evaluate` (the batched twin of
    :func:`hybrid_sched.evaluator.evaluate`, held equal to it by a test).
    Plans are ranked lexicographically: first by the total amount of broken
    hard constraints (hard balance, hard deadlines; 0 for a valid plan), then
    by the objective, so a valid plan always beats an invalid one and no
    penalty weight has to be tuned.

Stopping and determinism
    The GA stops at the generation cap (``budget.iterations``, else the
    ``max_generations`` setting) or when the time budget would run out
    during the next generation, whichever comes first. The same seed and a
    generation cap that is reached before the time limit give the same plan
    and the same ``stats["best_per_generation"]`` on every run; when the
    wall clock stops the run, the number of generations (and so the plan)
    may differ from run to run. Under ``Budget(deterministic=True)`` without
    a cap, the cap is ``deterministic_generations`` (1000); a run that the
    time limit stops first logs a warning.

Status
    The best plan goes through :func:`hybrid_sched.solution.build_solution`
    with ``feasible`` only when the exact evaluator finds it valid, else
    ``unknown`` (the best attempt is still returned). The GA never claims
    ``optimal`` and gives no bound.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from hybrid_sched.batch_eval import batch_evaluate, decode_plan, labels_from_cuts
from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.solution import NO_PROOF, Solution, build_solution
from solvers.base import Budget
from solvers.rule import dispatch_shortest_first

logger = logging.getLogger(__name__)

_CLONE_TRIES = 10
"""Mutations tried on a clone before it is kept as it is."""


def order_crossover(parent1: np.ndarray, parent2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Order crossover (OX) of pairs of permutations, vectorised over the pairs.

    The child keeps a random slice ``[lo, hi]`` of ``parent1`` in place and
    fills the other positions, starting after ``hi`` and wrapping around,
    with the remaining tasks in the order they appear in ``parent2`` read
    from after ``hi``.

    Parameters
    ----------
    parent1, parent2
        ``(K, n)`` permutations of ``0..n-1``.
    rng
        Source of the slice bounds.

    Returns
    -------
    numpy.ndarray
        ``(K, n)`` child permutations.
    """
    k, n = parent1.shape
    if n < 2 or k == 0:
        return parent1.copy()
    rows = np.arange(k)[:, None]
    idx = np.arange(n)[None, :]
    ends = np.sort(rng.integers(0, n, size=(k, 2)), axis=1)
    lo, hi = ends[:, :1], ends[:, 1:]
    in_slice = (idx >= lo) & (idx <= hi)  # by position
    task_in_slice = np.zeros((k, n), dtype=bool)
    np.put_along_axis(task_in_slice, parent1, in_slice, axis=1)
    rotated = (hi + 1 + idx) % n  # positions read / written, starting after the slice
    p2_rot = np.take_along_axis(parent2, rotated, axis=1)
    keep = ~np.take_along_axis(task_in_slice, p2_rot, axis=1)
    src = np.take_along_axis(p2_rot, np.argsort(~keep, axis=1, stable=True), axis=1)
    free = ~np.take_along_axis(in_slice, rotated, axis=1)
    dst = np.take_along_axis(rotated, np.argsort(~free, axis=1, stable=True), axis=1)
    fill = idx < (n - (hi - lo + 1))  # first n - slice_length entries of src / dst
    child = parent1.copy()
    child[np.broadcast_to(rows, (k, n))[fill], dst[fill]] = src[fill]
    return child


class GeneticSolver:
    """Genetic algorithm on giant tours with cut points (see the module docstring).

    Parameters
    ----------
    population_size
        Individuals per generation (>= 2).
    tournament_size
        Contestants per tournament (>= 1).
    crossover_rate
        Probability that a child is made by order crossover, in [0, 1].
    mutation_rate
        Probability that a child is mutated, in [0, 1].
    num_elites
        Best individuals copied unchanged into the next generation
        (0 <= num_elites < population_size).
    max_generations
        Generation cap used when the budget gives none (``budget.iterations``
        wins when set); None: run until the time budget is spent.
    replace_clones
        Mutate every child that repeats a plan already in the next
        generation (see the module docstring); False gives the plain GA.
    deterministic_generations
        Generation cap used under ``Budget(deterministic=True)`` when neither
        the budget nor ``max_generations`` gives one, so that ``solve
        --deterministic`` is reproducible as long as the cap is reached
        within the time limit.
    stall_generations
        The run ends (``stop_reason`` ``"stall"``) after this many generations
        in a row without a better best plan: nothing is left to do, so a huge
        time limit does not keep it running (None: ``max(200, 10 n)`` for n
        tasks; 0: never).
    """

    name = "ga"

    def __init__(
        self,
        population_size: int = 50,
        tournament_size: int = 3,
        crossover_rate: float = 0.9,
        mutation_rate: float = 0.1,
        num_elites: int = 2,
        max_generations: int | None = None,
        replace_clones: bool = True,
        deterministic_generations: int = 1000,
        stall_generations: int | None = None,
    ):
        if int(population_size) != population_size or population_size < 2:
            raise ValueError(f"population_size: must be an integer >= 2 (got {population_size!r})")
        if int(tournament_size) != tournament_size or tournament_size < 1:
            raise ValueError(f"tournament_size: must be an integer >= 1 (got {tournament_size!r})")
        for label, rate in (("crossover_rate", crossover_rate), ("mutation_rate", mutation_rate)):
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"{label}: must be in [0, 1] (got {rate!r})")
        if int(num_elites) != num_elites or not 0 <= num_elites < population_size:
            raise ValueError(f"num_elites: must be an integer in [0, population_size) (got {num_elites!r})")
        if max_generations is not None and (int(max_generations) != max_generations or max_generations < 0):
            raise ValueError(f"max_generations: must be an integer >= 0 or None (got {max_generations!r})")
        self.population_size = int(population_size)
        self.tournament_size = int(tournament_size)
        self.crossover_rate = float(crossover_rate)
        self.mutation_rate = float(mutation_rate)
        self.num_elites = int(num_elites)
        self.max_generations = None if max_generations is None else int(max_generations)
        self.replace_clones = bool(replace_clones)
        if int(deterministic_generations) != deterministic_generations or deterministic_generations < 0:
            raise ValueError(f"deterministic_generations: must be an integer >= 0 (got {deterministic_generations!r})")
        self.deterministic_generations = int(deterministic_generations)
        if stall_generations is not None and (int(stall_generations) != stall_generations or stall_generations < 0):
            raise ValueError(f"stall_generations: must be an integer >= 0 or None (got {stall_generations!r})")
        self.stall_generations = None if stall_generations is None else int(stall_generations)

    # -- population ---------------------------------------------------------------
    def _initial_population(self, ci: CompiledInstance, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The rule's plan as individual 0, then random tours with random cut points."""
        n, m, size = ci.num_tasks, ci.num_agvs, self.population_size
        tours = np.argsort(rng.random((size, n)), axis=1)
        cuts = np.sort(rng.integers(0, n + 1, size=(size, m - 1)), axis=1)
        rule = dispatch_shortest_first(ci)
        tours[0] = [t for route in rule for t in route]
        cuts[0] = np.cumsum([len(route) for route in rule[:-1]], dtype=np.int64)
        return tours, cuts

    @staticmethod
    def _fitness_rank(objective: np.ndarray, hard_violation: np.ndarray) -> np.ndarray:
        """Rank of each individual: least hard-violation amount first, then lowest objective."""
        sorted_idx = np.lexsort((objective, hard_violation))
        rank = np.empty(len(sorted_idx), dtype=np.int64)
        rank[sorted_idx] = np.arange(len(sorted_idx))
        return rank

    def _tournament(self, rank: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
        """Indices of ``count`` tournament winners."""
        contestants = rng.integers(0, len(rank), size=(count, self.tournament_size))
        best = np.argmin(rank[contestants], axis=1)
        return contestants[np.arange(count), best]

    @staticmethod
    def _mutate_one(tour: np.ndarray, cut: np.ndarray, rng: np.random.Generator) -> None:
        """One random mutation in place: swap, insertion, or a cut point moved."""
        n, m_cuts = len(tour), len(cut)
        kinds = (("swap", "insertion") if n >= 2 else ()) + (("cut",) if m_cuts else ())
        if not kinds:
            return
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == "cut":
            cut[rng.integers(m_cuts)] = rng.integers(0, n + 1)
            cut.sort()
            return
        i, j = rng.choice(n, size=2, replace=False).tolist()
        if kind == "swap":
            tour[i], tour[j] = tour[j], tour[i]
        else:  # the task at position i moves to position j
            tour[:] = np.insert(np.delete(tour, i), j, tour[i])

    def _mutate(self, tours: np.ndarray, cuts: np.ndarray, rng: np.random.Generator) -> None:
        """Mutate each child with probability ``mutation_rate``, in place."""
        for c in np.flatnonzero(rng.random(len(tours)) < self.mutation_rate).tolist():
            self._mutate_one(tours[c], cuts[c], rng)

    def _replace_clones(self, tours: np.ndarray, cuts: np.ndarray, elite_tours: np.ndarray,
                        elite_cuts: np.ndarray, rng: np.random.Generator) -> int:
        """Mutate, in place, every child that repeats a plan already in the next generation.

        Returns the number of children changed. The chromosome is a bijection
        onto plans, so equal chromosomes are equal plans. A child still a
        clone after a few tries (tiny plan spaces) is kept.
        """
        seen = {t.tobytes() + c.tobytes() for t, c in zip(elite_tours, elite_cuts)}
        changed = 0
        for c in range(len(tours)):
            key = tours[c].tobytes() + cuts[c].tobytes()
            tries = 0
            while key in seen and tries < _CLONE_TRIES:
                self._mutate_one(tours[c], cuts[c], rng)
                key = tours[c].tobytes() + cuts[c].tobytes()
                tries += 1
            changed += tries > 0
            seen.add(key)
        return changed

    def _offspring(self, tours: np.ndarray, cuts: np.ndarray, rank: np.ndarray,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Children by tournament selection, order crossover and mutation."""
        count = self.population_size - self.num_elites
        first = self._tournament(rank, count, rng)
        second = self._tournament(rank, count, rng)
        child_tours = tours[first].copy()
        child_cuts = cuts[first].copy()
        cross = rng.random(count) < self.crossover_rate
        if cross.any():
            child_tours[cross] = order_crossover(tours[first[cross]], tours[second[cross]], rng)
            pick = rng.random((int(cross.sum()), cuts.shape[1])) < 0.5
            mixed = np.where(pick, cuts[first[cross]], cuts[second[cross]])
            child_cuts[cross] = np.sort(mixed, axis=1)
        self._mutate(child_tours, child_cuts, rng)
        return child_tours, child_cuts

    # -- solve ----------------------------------------------------------------------
    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution:
        """Evolve plans until the generation cap or the time budget; return the best one.

        Above :data:`solvers.rule.MAX_FULL_TASKS` tasks, or when the dense distance matrix the
        batched evaluator reads would not fit the time left, the rule plan (``stats.fallback``).

        Parameters
        ----------
        ci
            The compiled instance.
        budget
            Time limit, and optionally a generation cap (``iterations``).
        seed
            Seeds the ``numpy.random.Generator`` behind every random choice.

        Returns
        -------
        Solution
            Status ``feasible`` (valid plan) or ``unknown`` (the best plan
            breaks a hard constraint), never ``optimal``; ``stats`` holds
            ``best_per_generation`` (index 0: the first population),
            ``generations``, ``evaluations``, ``stop_reason`` and
            ``ga_objective`` (the batched fitness of the returned plan).
        """
        from solvers.rule import fallback_solution, oversize

        too_big = oversize(ci, budget)
        if too_big:
            return fallback_solution(ci, budget, self.name, too_big, seed=seed)
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        n, m = ci.num_tasks, ci.num_agvs
        cap = budget.iterations if budget.iterations is not None else self.max_generations
        if cap is None and budget.deterministic:
            cap = self.deterministic_generations

        tours, cuts = self._initial_population(ci, rng)
        ev = batch_evaluate(ci, tours, labels_from_cuts(cuts, n))
        objective, hard = ev.objective, ev.hard_violation
        rank = self._fitness_rank(objective, hard)
        evaluations = len(rank)
        best_i = int(np.argmin(rank))
        best_curve = [float(objective[best_i])]
        elapsed = [time.perf_counter() - t0]
        generation, gen_time, clones = 0, 0.0, 0
        best_key, since_best = (float(hard[best_i]), float(objective[best_i])), 0
        stall_cap = max(200, 10 * n) if self.stall_generations is None else self.stall_generations
        stop_reason = "generation_cap"
        while cap is None or generation < cap:
            if budget.remaining() <= gen_time:
                stop_reason = "time_limit"
                break
            g0 = time.perf_counter()
            elites = np.argsort(rank, kind="stable")[: self.num_elites]
            child_tours, child_cuts = self._offspring(tours, cuts, rank, rng)
            if self.replace_clones:
                clones += self._replace_clones(child_tours, child_cuts, tours[elites], cuts[elites], rng)
            child_ev = batch_evaluate(ci, child_tours, labels_from_cuts(child_cuts, n))
            evaluations += len(child_tours)
            tours = np.concatenate([tours[elites], child_tours])
            cuts = np.concatenate([cuts[elites], child_cuts])
            objective = np.concatenate([objective[elites], child_ev.objective])
            hard = np.concatenate([hard[elites], child_ev.hard_violation])
            rank = self._fitness_rank(objective, hard)
            best_i = int(np.argmin(rank))
            best_curve.append(float(objective[best_i]))
            generation += 1
            key = (float(hard[best_i]), float(objective[best_i]))
            since_best = 0 if key < best_key else since_best + 1
            best_key = min(best_key, key)
            if stall_cap and since_best >= stall_cap:
                stop_reason = "stall"
                break
            gen_time = time.perf_counter() - g0
            elapsed.append(time.perf_counter() - t0)
        if budget.deterministic and stop_reason == "time_limit":
            logger.warning("ga: the time limit stopped the run after %d generations, before the generation cap; "
                           "the result may differ from run to run", generation)

        routes = decode_plan(tours[best_i], labels_from_cuts(cuts[best_i : best_i + 1], n)[0], m)
        stats = {
            "generations": generation,
            "evaluations": evaluations,
            "generation_cap": cap,
            "clones_replaced": clones,
            "stop_reason": stop_reason,
            "best_per_generation": best_curve,
            "elapsed_s_per_generation": elapsed,
            "ga_objective": best_curve[-1],
            "population_size": self.population_size,
            "tournament_size": self.tournament_size,
            "crossover_rate": self.crossover_rate,
            "mutation_rate": self.mutation_rate,
            "num_elites": self.num_elites,
            "replace_clones": self.replace_clones,
        }
        logger.info("ga: %d generations, %d evaluations, best objective %.6g (%s)",
                    generation, evaluations, best_curve[-1], stop_reason)
        return build_solution(ci, self.name, routes, NO_PROOF, runtime_s=time.perf_counter() - t0,
                              seed=seed, stats=stats)

