"""The hybrid's search portfolio: the ls solver's search is one of its arms; CP-SAT gets small instances; start-up."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import solvers.portfolio as portfolio
from hybrid_sched.compiled import PLAIN_BFS_MAX_WORK, compile_instance
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import load_instance, parse_instance
from rl.hybrid import HybridSolver
from solvers.base import Budget
from solvers.incumbent import Incumbent, as_plan
from solvers.portfolio import SearchPortfolio
from solvers.rule import dispatch_shortest_first

ROOT = Path(__file__).resolve().parents[2]
SMALL_GRID = ROOT / "instances" / "small" / "small-05-wh12x16-t12a4-return.json"
TINY = ROOT / "instances" / "tiny" / "tiny-06-wh-t6a3-paperlike.json"


def _generated(num_tasks: int, num_agvs: int, seed: int, rows: int = 12, cols: int = 16):
    cfg = GeneratorConfig(map="warehouse", num_tasks=num_tasks, num_agvs=num_agvs, seed=seed, rows=rows, cols=cols)
    return compile_instance(parse_instance(generate_instance(cfg), "<generated>"))


class _Recorder:
    """Stands in for ``solvers.local_search.improve``: records each call's start, random state and deadline."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __call__(self, ci, routes, deadline, rng, **kw):
        self.calls.append((as_plan(routes), rng.bit_generator.state, deadline))
        return as_plan(routes)


def _run(ci, starts, budget, seed, monkeypatch, **switches):
    rec = _Recorder()
    monkeypatch.setattr(portfolio, "_local_search", lambda: rec)
    best = Incumbent()
    for r in starts:
        best.offer(ci, r, "start")
    search = SearchPortfolio(**switches)
    stats = {"errors": [], **search.new_stats()}
    search.run(ci, budget, seed, best, stats, lambda stage: None, starts)
    return rec.calls, stats


def test_one_start_is_the_ls_solvers_search(monkeypatch):
    """With the rule plan as the only start, one local search runs: from it, with ``default_rng(seed)``, to the end."""
    ci = _generated(30, 4, 1)
    assert ci.num_tasks > portfolio.FULL_MAX_TASKS
    rule = as_plan(dispatch_shortest_first(ci))
    budget = Budget(time_limit_s=2.0)
    calls, stats = _run(ci, [rule], budget, 7, monkeypatch, mip=False)
    assert len(calls) == 1
    routes, state, deadline = calls[0]
    assert routes == rule and state == np.random.default_rng(7).bit_generator.state
    assert deadline >= budget.deadline - portfolio.RESERVE_S - 0.5  # the whole budget, not a slice of it
    assert stats["portfolio_starts"] == 1


def test_the_rule_plans_arm_keeps_the_ls_stream_beside_a_better_start(monkeypatch):
    """A better start runs first; the rule plan still gets an arm, with the ls solver's random stream."""
    ci = _generated(30, 4, 2)
    rule = as_plan(dispatch_shortest_first(ci))
    better = as_plan(portfolio._local_search()(ci, rule, float("inf"), np.random.default_rng(0), max_iters=30))
    budget = Budget(time_limit_s=30.0)
    calls, stats = _run(ci, [rule, better], budget, 5, monkeypatch, mip=False)
    assert stats["portfolio_starts"] == 2
    assert [c[0] for c in calls[:2]] == [better, rule]
    assert calls[1][1] == np.random.default_rng(5).bit_generator.state


def test_whole_instances_go_to_cpsat_without_the_policy():
    """At most FULL_MAX_TASKS tasks: no policy stage, CP-SAT solves the whole instance (and proves tiny ones)."""
    ci = load_instance(TINY)
    sol = HybridSolver(policy=True).solve(ci, Budget(time_limit_s=60.0), seed=0)  # ends at the proof (a few seconds)
    assert "skipped" in sol.stats["rl"] and "CP-SAT" in sol.stats["rl"]["skipped"]
    assert sol.stats.get("full", {}).get("status") in ("optimal", "feasible"), sol.stats  # CP-SAT ran on it
    assert (sol.status == "optimal") == (sol.stats["full"]["status"] == "optimal")


def test_whole_instances_run_one_local_search_with_cpsat_beside_or_in_a_pause():
    """The ls solver's search pauses for CP-SAT's one solve (hybrid-beside, two workers: runs beside it); either way
    CP-SAT's proof ends it early. hybrid-serial: a slice, CP-SAT, then a new search."""
    from solvers import get_solver

    ci = load_instance(TINY)
    for name, workers, how in (("hybrid-beside", 2, "beside"), ("hybrid-beside", 1, "paused"),
                               ("hybrid", 2, "paused"), ("hybrid", 1, "paused")):
        t = time.monotonic()
        sol = get_solver(name).solve(ci, Budget(time_limit_s=60.0, workers=workers), seed=0)
        assert sol.stats["whole"] == how and sol.status == "optimal" and sol.stats["stop_reason"] == "optimal"
        assert time.monotonic() - t < 50  # the proof stopped the local search long before the limit
        assert sol.stats["ls"]["slices"] == 1
    sol = get_solver("hybrid-serial").solve(ci, Budget(time_limit_s=60.0, workers=2), seed=0)
    assert "whole" not in sol.stats and sol.status == "optimal"


@pytest.mark.parametrize("workers", [1, 2])
def test_whole_local_search_is_the_ls_solvers_own(monkeypatch, workers):
    """The search beside (or paused for) CP-SAT starts from the first start (the rule plan) with
    ``default_rng(seed)``, to the end of the budget, and gives CP-SAT its best so far as the hint."""
    ci = load_instance(TINY)
    rule = as_plan(dispatch_shortest_first(ci))
    hints: list = []
    unproven = SimpleNamespace(status="feasible", objective=None, bound=None, routes=None, stats={})
    monkeypatch.setattr(portfolio, "cpsat_solve", lambda sub, b, time_s, seed, hint: hints.append(hint) or unproven)
    import ortools.sat.python.cp_model  # noqa: F401  (in already: CP-SAT starts at once)

    budget = Budget(time_limit_s=1.0, workers=workers)
    calls, stats = _run(ci, [rule], budget, 7, monkeypatch, together="beside")
    assert len(calls) == 1 and stats["whole"] == ("beside" if workers == 2 else "paused")
    routes, state, deadline = calls[0]
    assert routes == rule and state == np.random.default_rng(7).bit_generator.state
    assert deadline >= budget.deadline - portfolio.RESERVE_S - 0.2
    assert hints == [rule]  # the recorder reports no new best: the hint is the start
    assert stats["full"]["status"] == "feasible"


def test_qp_is_out_of_the_default_and_in_hybrid_qp():
    from solvers import get_solver

    assert not get_solver("hybrid").use_qp and get_solver("hybrid-qp").use_qp
    assert not get_solver("hybrid").use_policy and get_solver("hybrid-policy").use_policy
    assert not get_solver("hybrid-nopolicy").use_policy


@pytest.mark.parametrize("seed", [3, 4])
def test_plain_grid_search_is_scipys_breadth_first_search(seed):
    """Small grids are searched without scipy: the same order and predecessors as ``breadth_first_order``."""
    from scipy.sparse.csgraph import breadth_first_order

    ci = _generated(10, 3, seed, rows=20, cols=24)
    g = ci.map_graph
    assert g.num_nodes * 23 <= PLAIN_BFS_MAX_WORK and g._neighbours is not None
    for source in range(0, g.num_nodes, 5):
        order, pred = g.search(source)
        ref_order, ref_pred = breadth_first_order(g.csr, source, directed=True, return_predecessors=True)
        assert np.array_equal(order, ref_order) and np.array_equal(pred, ref_pred)


def test_small_grid_solve_imports_neither_scipy_nor_torch():
    """A solve on a small grid, paths included: no scipy (plain searches), no torch (numpy policy), no OSQP (no QP).

    The budget starts after the imports (a loaded machine's start-up is not what this checks).
    """
    code = ("import sys; from hybrid_sched.instance import load_instance; "
            "from hybrid_sched.solution import solution_to_dict; from solvers import Budget, get_solver; "
            f"ci = load_instance({str(SMALL_GRID)!r}); solver = get_solver('hybrid-nomip'); "
            "sol = solver.solve(ci, Budget(time_limit_s=1.0), seed=0); doc = solution_to_dict(ci, sol); "
            "print(sol.status, 'rl' in sol.stats, sorted(m for m in ('scipy', 'torch', 'osqp') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert proc.stdout.strip() == "feasible True []", (proc.stdout, proc.stderr)


def test_cpsat_turn_is_a_known_mode():
    """CP-SAT's turn in the one local search comes on a stall (the default) or after a share; nothing else."""
    from solvers import get_solver

    assert SearchPortfolio().turn == "stall" and get_solver("hybrid-fixedturn").search().turn == "share"
    with pytest.raises(ValueError, match="turn"):
        SearchPortfolio(turn="later")


def test_an_error_beside_the_search_ends_it_at_once(monkeypatch):
    """An exception in CP-SAT's turn stops the search at its next batch (not at the end of a long budget), and the
    hybrid keeps its incumbent and says what failed."""

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(portfolio, "cpsat_solve", broken)
    monkeypatch.setattr(portfolio, "TURN_STALL_SHARE", 0.0)  # CP-SAT's turn at once
    endless = portfolio._local_search()
    monkeypatch.setattr(portfolio, "_local_search", lambda: lambda *a, **kw: endless(*a, stall_optima=0, **kw))
    import ortools.sat.python.cp_model  # noqa: F401  (in already)

    ci = load_instance(TINY)
    t = time.monotonic()
    sol = HybridSolver().solve(ci, Budget(time_limit_s=60.0, workers=1), seed=0)
    assert time.monotonic() - t < 30
    assert sol.status == "feasible" and any("boom" in e for e in sol.stats["errors"])
