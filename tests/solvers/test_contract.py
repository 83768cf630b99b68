"""One contract test over the whole solver registry.

Every solver of :func:`solvers.registry.available` is run on the spec
examples and on small random instances of every map form (built as dicts
here) and must:

- return a :class:`~hybrid_sched.solution.Solution` named after its registry
  entry, whose file form passes :func:`~hybrid_sched.solution.check_solution`
  with no problem (times, figures, violations, paths all agree with the
  evaluator);
- be honest: ``optimal`` equals the brute-force optimum (relative 1e-4);
  a schedule never beats the optimum; ``infeasible`` only when brute force
  proves it; a ``bound`` never exceeds the optimum;
- return within its budget (spec section 6: 10 % + 1 s of wall time, or of
  CPU time when the machine is loaded);
- with ``Budget(deterministic=True)`` and a fixed seed, give the same plan
  and objective twice (the promise of ``solve --deterministic``), on a fake
  clock (``tests/conftest.py``): the comparison never depends on how loaded
  the machine is.

Every registered solver must import (a module that does not is a failure, not
a skip), and none may decline these cases: they are far below the size caps
of ``brute`` and ``mip`` (the only solvers that raise ``SolverRefusedError``).
"""

from __future__ import annotations

import importlib
import json
import math
import time
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import STATUSES, Solution, check_solution, solution_to_dict
from solvers import Budget, available, get_solver
from solvers.brute import BruteForceSolver
from solvers.registry import _targets

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
TIME_LIMIT_S = 1.0
ITERATIONS = 40
"""Iteration cap (GA generations, LNS rounds) so that heuristics stop on work, not on the clock."""
DETERMINISTIC_LIMIT_S = 2.0
"""Budget (on the fake clock) of the same-seed runs: 2,000 clock reads.

The exact solvers end on their proof, the heuristics on their cap or these reads."""
REL = 1e-4

EXAMPLE_NAMES = ["ex-000-grid", "ex-005-graph", "ex-007-euclid", "ex-008-graph", "ex-012-hard-balance",
                 "ex-013-hard-deadlines", "ex-014-infeasible"]


def _random_doc(kind: str, seed: int) -> dict:
    """A small random instance dict (<= 4 tasks, <= 3 AGVs) of one map form."""
    rng = np.random.default_rng(seed)
    if kind == "grid":
        h, w = int(rng.integers(3, 6)), int(rng.integers(3, 7))
        rows = ["".join("@" if (r % 2 == 1 and c % 3 == 1 and rng.random() < 0.7) else "." for c in range(w))
                for r in range(h)]  # isolated blocks: the free cells stay connected
        keys = [f"r{r}c{c}" for r in range(h) for c in range(w) if rows[r][c] == "."]
        mp: dict = {"grid": rows}
    else:
        n = int(rng.integers(3, 7))
        pts = rng.choice(100, size=n, replace=False)
        keys = [f"n{i}" for i in range(n)]
        nodes = [{"id": k, "x": float(p % 10), "y": float(p // 10)} for k, p in zip(keys, pts)]
        if kind == "euclidean":
            mp = {"metric": "euclidean", "nodes": nodes}
        else:
            edges = [{"from": a, "to": b, "bidirectional": bool(rng.random() < 0.7)}
                     for a, b in zip(keys, keys[1:] + keys[:1])]
            for _ in range(int(rng.integers(0, 4))):
                a, b = rng.choice(keys, size=2, replace=False)
                edges.append({"from": str(a), "to": str(b), "length": float(rng.uniform(1, 15))})
            mp = {"nodes": nodes, "edges": edges}
    num_agvs, num_tasks = int(rng.integers(1, 4)), int(rng.integers(2, 5))
    agvs = [{"id": f"agv{i}", "start": str(rng.choice(keys)), "speed": float(rng.choice([1.0, 1.5, 0.8])),
             "available_at": float(rng.choice([0.0, 0.0, rng.uniform(0, 5)]))} for i in range(num_agvs)]
    if rng.random() < 0.3:
        agvs[0]["max_distance"] = float(rng.uniform(5, 30))
    tasks = []
    for j in range(num_tasks):
        t = {"id": f"t{j}", "pickup": str(rng.choice(keys)), "delivery": str(rng.choice(keys)),
             "release": float(rng.choice([0.0, rng.uniform(0, 20)])),
             "pickup_service": float(rng.uniform(0, 3)), "delivery_service": float(rng.uniform(0, 3)),
             "weight": float(rng.choice([1.0, 2.0]))}
        if rng.random() < 0.6:
            t["due"] = t["release"] + float(rng.uniform(5, 40))
        tasks.append(t)
    modes = ["soft", "soft", "hard", "off"]
    return {
        "format": "hybrid-sched/instance@1", "name": f"contract-{kind}-{seed}", "map": mp,
        "agvs": agvs, "tasks": tasks,
        "time_unit": str(rng.choice(["s", "min"])),
        "objective": {"makespan": 1.0, "mean_completion": float(rng.choice([0.0, 0.5])),
                      "distance": float(rng.choice([0.0, 0.1])),
                      "tardiness": {"alpha": 1.0, "k": float(rng.choice([1, 1, 2]))}},
        "constraints": {"zeta": float(rng.uniform(1.1, 2.0)), "balance": str(rng.choice(modes)),
                        "deadlines": str(rng.choice(modes)), "return_to_start": bool(rng.random() < 0.3),
                        "penalty": {"mu": 10.0, "a": 1, "b": 1}},
    }


CASES = [f"example:{n}" for n in EXAMPLE_NAMES] + [f"{kind}:{seed}" for kind in ("graph", "grid", "euclidean")
                                                     for seed in (1, 2)]


@cache
def _compiled(case: str):
    source, _, key = case.partition(":")
    if source == "example":
        return load_instance(EXAMPLES / f"{key}.json")
    return compile_instance(parse_instance(_random_doc(source, int(key)), case))


@cache
def _optimum(case: str) -> float | None:
    """Brute force's proven optimum (None: proven infeasible)."""
    sol = BruteForceSolver().solve(_compiled(case), Budget(time_limit_s=120.0))
    assert sol.status in ("optimal", "infeasible"), f"{case}: brute did not finish"
    return sol.objective if sol.status == "optimal" else None


def _solve(name: str, case: str, seed: int = 0, deterministic: bool = False,
           time_limit_s: float = TIME_LIMIT_S) -> tuple[Solution, float, float]:
    """The solution, the wall seconds and the CPU seconds (every thread of this process) of one solve."""
    solver = get_solver(name)
    ci = _compiled(case)
    t0, c0 = time.monotonic(), time.process_time()
    sol = solver.solve(ci, Budget(time_limit_s=time_limit_s, iterations=ITERATIONS, workers=1,
                                  deterministic=deterministic), seed)
    return sol, time.monotonic() - t0, time.process_time() - c0


def test_every_registered_solver_imports():
    """Each entry point's module imports (an import error fails here, by name, instead of being skipped)."""
    for name, target in _targets().items():
        module, _, attr = target.partition(":")
        assert hasattr(importlib.import_module(module), attr), f"{name}: {target} not found"


def test_registry_is_not_empty():
    """The contract runs over something: at least the oracle and the rule baseline."""
    assert {"brute", "rule"} <= set(available())


def test_random_cases_are_valid_and_small():
    """The random instances parse, compile and stay small enough for brute force."""
    from solvers.brute import num_plans

    for case in CASES:
        ci = _compiled(case)
        assert num_plans(ci.num_tasks, ci.num_agvs) <= 5_000


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", available())
def test_solver_contract(name, case):
    """Valid file form, honest status and bound, within the time budget."""
    sol, wall, cpu = _solve(name, case)
    ci = _compiled(case)
    assert isinstance(sol, Solution)
    assert sol.solver == name
    assert sol.status in STATUSES
    # Within the budget (spec section 6), robust to load: a solver that works past its deadline
    # spends the CPU time as well as the wall time, so it fails whatever the load; on a loaded
    # machine (2 cores, load 9: this process got 36 % of a core) the wall time alone overran 2.1 s
    # for a 1 s budget while the solver spent well under 1 s of CPU.
    assert min(wall, cpu) <= TIME_LIMIT_S * 1.1 + 1.0, \
        f"{name} took {wall:.2f} s wall and {cpu:.2f} s CPU for a {TIME_LIMIT_S} s budget"

    doc = json.loads(json.dumps(solution_to_dict(ci, sol), allow_nan=False))
    check = check_solution(ci, doc, f"{name}:{case}")
    assert not check.problems, check.problems

    opt = _optimum(case)
    if sol.status == "optimal":
        assert opt is not None, f"{name} claims optimal on an infeasible instance"
        assert math.isclose(sol.objective, opt, rel_tol=REL, abs_tol=REL), (sol.objective, opt)
    if sol.status == "infeasible":
        assert opt is None, f"{name} claims infeasible but brute force finds {opt}"
    if sol.status in ("optimal", "feasible"):
        assert opt is not None
        assert sol.objective >= opt * (1 - 1e-9) - 1e-9, f"{name} beats the proven optimum: {sol.objective} < {opt}"
    if sol.bound is not None and opt is not None:
        assert sol.bound <= opt * (1 + REL) + REL, f"{name}: bound {sol.bound} above the optimum {opt}"


@pytest.mark.parametrize("case", ["example:ex-008-graph", "grid:2"])
@pytest.mark.parametrize("name", available())
def test_same_seed_same_objective(name, case, fake_clock):
    """With Budget(deterministic=True), the same seed gives the same status, plan and objective.

    The runs read a fake clock (``tests/conftest.py``: each read advances 1 ms)
    under a generous budget (``DETERMINISTIC_LIMIT_S``), so the comparison
    depends on no wall-clock time and cannot fail, or pass, because of the
    machine's load; what it catches is hidden randomness (an unseeded
    generator, set order, a race between threads).
    """
    get_solver(name)  # import the solver's modules first: their clock aliases are patched too
    _compiled(case)
    clock = fake_clock()
    runs = []
    for _ in range(2):
        clock.reset()
        sol, _, _ = _solve(name, case, seed=7, deterministic=True, time_limit_s=DETERMINISTIC_LIMIT_S)
        runs.append(sol)
    first, second = runs
    assert first.status == second.status
    assert first.routes == second.routes
    assert (first.objective is None and second.objective is None) or \
        math.isclose(first.objective, second.objective, rel_tol=1e-12, abs_tol=1e-12)


def test_fake_clock_reaches_the_solvers_aliases(fake_clock):
    """The fixture behind the same-seed test patches time and module aliases of it (local_search._now)."""
    from solvers import local_search

    clock = fake_clock()
    readings = [local_search._now(), time.monotonic(), time.perf_counter()]
    assert clock.reads == 3 and readings == sorted(readings) and readings[-1] == clock.now
