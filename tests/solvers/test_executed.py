"""Solvers on conflict-aware instances (conflicts.md): orders executed, the conflict-free optimum as the bound.

On a crossing where every plan must wait, an exact solver's conflict-free optimum is reported as
``bound`` and the status is ``feasible`` (the executed objective is above it); where nothing has to
wait the proof stands (``optimal``). The executed phase of ``ls`` and ``hybrid``
(:mod:`solvers.executed`) never returns a worse executed plan than the ones it started from.
"""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate_executed, plan_key
from hybrid_sched.execute import execute
from hybrid_sched.instance import parse_instance
from hybrid_sched.solution import solution_to_dict
from solvers.base import Budget
from solvers.executed import finish, reserve
from solvers.registry import get_solver


def _cross(conflicts: str = "avoid") -> dict:
    """A plus-shaped map: AGVs at W and N, tasks at E and S; both legs cross C at t = 1 in every split."""
    pos = {"C": (0, 0), "N": (0, 1), "S": (0, -1), "E": (1, 0), "W": (-1, 0)}
    return {
        "format": "hybrid-sched/instance@1",
        "name": "cross",
        "map": {"nodes": [{"id": k, "x": float(x), "y": float(y)} for k, (x, y) in pos.items()],
                "edges": [{"from": "C", "to": k} for k in "NSEW"]},
        "agvs": [{"id": "a", "start": "W"}, {"id": "b", "start": "N"}],
        "tasks": [{"id": "east", "pickup": "E", "delivery": "E"}, {"id": "south", "pickup": "S", "delivery": "S"}],
        "constraints": {"conflicts": conflicts},
    }


def _line() -> dict:
    """Four nodes in a row, an AGV at each end with a task next to it: nobody has to wait."""
    return {
        "format": "hybrid-sched/instance@1",
        "name": "line",
        "map": {"nodes": [{"id": f"n{i}", "x": float(i), "y": 0.0} for i in range(4)],
                "edges": [{"from": f"n{i}", "to": f"n{i + 1}"} for i in range(3)]},
        "agvs": [{"id": "a", "start": "n0"}, {"id": "b", "start": "n3"}],
        "tasks": [{"id": "t0", "pickup": "n1", "delivery": "n0"}, {"id": "t1", "pickup": "n2", "delivery": "n3"}],
        "constraints": {"conflicts": "avoid"},
    }


def _ci(doc: dict):
    return compile_instance(parse_instance(doc))


@pytest.mark.parametrize("solver", ["cpsat", "hybrid"])
def test_conflict_free_optimum_is_the_bound_when_waiting_is_forced(solver):
    """Every split crosses C: executed makespan 3 > conflict-free optimum 2, reported as bound, status feasible."""
    # generous limits: both prove within a second on a quiet machine and stop there
    off = get_solver("cpsat").solve(_ci(_cross("off")), Budget(30.0), seed=0)
    assert off.status == "optimal" and off.objective == pytest.approx(2.0)
    ci = _ci(_cross())
    sol = get_solver(solver).solve(ci, Budget(30.0 if solver == "cpsat" else 12.0), seed=0)
    assert sol.evaluation.metrics["conflicts"] == 0
    assert sol.objective == pytest.approx(3.0)
    assert sol.evaluation.metrics["execution_delay"] == pytest.approx(1.0)
    assert sol.status == "feasible"
    assert sol.bound == pytest.approx(off.objective)


def test_optimal_stands_when_nothing_waits():
    """Where the execution delays nothing, the exact solver's proof stands: optimal, objective = bound."""
    sol = get_solver("cpsat").solve(_ci(_line()), Budget(30.0), seed=0)
    assert sol.status == "optimal"
    assert sol.evaluation.metrics["execution_delay"] == pytest.approx(0.0)
    assert sol.objective == pytest.approx(sol.bound)


@pytest.mark.parametrize("solver", ["rule", "ls", "routing", "hybrid"])
def test_every_solver_is_executed_collision_free(solver):
    """A solver's orders come back executed: timed paths in the file, no conflict, figures from the execution."""
    ci = _ci(_cross())
    sol = get_solver(solver).solve(ci, Budget(1.5), seed=1)
    assert sol.status in ("feasible", "optimal")
    assert sol.evaluation.execution is not None and sol.evaluation.metrics["conflicts"] == 0
    doc = solution_to_dict(ci, sol)
    assert all("timed_path" in r for r in doc["routes"])


def _grid_instance(seed: int) -> dict:
    """A 5 x 8 grid with one shelf row and 4 AGVs, 10 tasks released at once (they get in each other's way)."""
    rng = np.random.default_rng(seed)
    rows = ["........", "........", ".@@.@@@.", "........", "........"]
    free = [(r, c) for r in range(5) for c in range(8) if rows[r][c] == "."]
    pick = rng.choice(len(free), size=24, replace=True)
    starts = rng.choice(len(free), size=4, replace=False)
    cell = [f"r{free[i][0]}c{free[i][1]}" for i in pick]
    return {
        "format": "hybrid-sched/instance@1",
        "name": f"grid-{seed}",
        "map": {"grid": rows},
        "agvs": [{"id": f"a{k}", "start": f"r{free[i][0]}c{free[i][1]}"} for k, i in enumerate(starts)],
        "tasks": [{"id": f"t{j}", "pickup": cell[2 * j], "delivery": cell[2 * j + 1], "pickup_service": 1.0}
                  for j in range(10)],
        "objective": {"makespan": 1.0, "mean_completion": 1.0},
        "constraints": {"conflicts": "avoid"},
    }


@pytest.mark.parametrize("seed", range(3))
def test_finish_never_worsens_the_executed_plan(seed):
    """The executed phase returns a plan at least as good (executed) as the start and the solver's plan."""
    ci = _ci(_grid_instance(seed))
    start_routes = [list(range(a, 10, 4)) for a in range(4)]
    solver_routes = [list(range(10))[a * 3:(a + 1) * 3] for a in range(3)] + [[9]]
    _, start = reserve(ci, start_routes, Budget(5.0))
    stats: dict = {}
    routes, ex = finish(ci, solver_routes, start, seed, stats, max_candidates=15)
    got = evaluate_executed(ci, routes, ex)
    assert got.metrics["conflicts"] == 0 and not ex.unresolved
    for base in (start_routes, solver_routes):
        ev = evaluate_executed(ci, base, execute(ci, base, seed=seed))
        assert plan_key(got) <= plan_key(ev)
    assert stats["executed"]["objective"] == pytest.approx(got.objective)
    assert stats["executed"]["candidates"] <= 15
