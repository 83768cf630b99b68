"""The exact solvers are bounded by the clock and by memory, and stop at their proof.

- The route enumerations (cpsat's labelling, mip's route model) stop at their
  caps as they grow: with a tiny cap the enumeration is given up, the solver
  goes on with the model that needs no routes, and its answer is still right
  (the brute-force optimum when it says optimal; never below it; a bound
  never above it).
- ``tests/data/repro/hard-balance-8-tasks.json`` (hard balance, a range limit:
  cpsat once ran past 100 s and 8.5 GB on it) returns within ``1.1 T + 1`` s
  and under 1 GB peak RSS at ``--time-limit 2`` for cpsat, mip and hybrid.
- With ``--time-limit 1e9`` cpsat, mip and hybrid return on a 10-task
  instance, and brute on a 6-task one, as soon as they have the proof.
- cpsat refuses to build a circuit model above its arc cap and returns the
  warm start as ``feasible``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import parse_instance
from solvers import cpsat
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.cpsat import CpSatSolver
from solvers.cpsat_circuit import BuildStopped, CircuitModel
from solvers.cpsat_routes import TooManyLabels, enumerate_columns
from solvers.mip import MipSolver

REPRO = Path(__file__).resolve().parents[1] / "data" / "repro" / "hard-balance-8-tasks.json"
RSS_CAP_KB = 1024 * 1024
REL = 1e-5


def _instance(seed: int, num_tasks: int, num_agvs: int, **kw):
    cfg = GeneratorConfig(num_tasks=num_tasks, num_agvs=num_agvs, seed=seed, **kw)
    return compile_instance(parse_instance(generate_instance(cfg)))


# hard balance with ranges (the repro's shape), soft balance with hard deadlines, squared tardiness
CASES = [
    {"seed": 11, "num_tasks": 5, "num_agvs": 3, "map": "euclidean", "balance": "hard", "zeta": 2.0,
     "deadlines": "off", "max_distance": 120.0, "mu": 1.0, "w_distance": 0.5},
    {"seed": 12, "num_tasks": 5, "num_agvs": 2, "balance": "soft", "deadlines": "hard", "tightness": (2.0, 4.0)},
    {"seed": 13, "num_tasks": 4, "num_agvs": 2, "map": "graph", "balance": "soft", "deadlines": "soft", "k": 2.0},
]


def _check_against(sol, brute) -> None:
    """``sol`` is right: valid, never below the optimum, bound never above it, optimal only at it."""
    if brute.status == "infeasible":
        assert sol.status in ("infeasible", "unknown")
        return
    opt = brute.objective
    assert sol.status in ("optimal", "feasible")
    assert sol.objective >= opt - REL * max(1.0, opt)
    if sol.bound is not None:
        assert sol.bound <= opt + REL * max(1.0, opt)
    if sol.status == "optimal":
        assert sol.objective == pytest.approx(opt, rel=REL, abs=1e-9)


@pytest.fixture
def no_quick_circuit(monkeypatch):
    """cpsat skips its short first circuit solve (which alone proves these tiny optima), so the route phase runs."""
    monkeypatch.setattr(cpsat, "QUICK_S", 0.0)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"seed{c['seed']}")
def test_cpsat_route_cap_falls_back_to_the_circuit_model(case, no_quick_circuit):
    """A cap of 2 labels stops cpsat's enumeration; the circuit model still gives a right answer."""
    ci = _instance(**case)
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = CpSatSolver(max_route_labels=2).solve(ci, Budget(time_limit_s=20.0), seed=0)
    assert sol.stats["route_enumeration"].startswith("stopped: ")
    assert "route_columns" not in sol.stats  # no set-partitioning model was built
    _check_against(sol, brute)


@pytest.mark.parametrize("case", CASES[:1], ids=lambda c: f"seed{c['seed']}")
def test_cpsat_column_cap_falls_back_too(case, no_quick_circuit):
    """A cap of one route per AGV stops the enumeration as well (checked as routes are kept)."""
    ci = _instance(**case)
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = CpSatSolver(max_route_columns=1).solve(ci, Budget(time_limit_s=20.0), seed=0)
    assert "routes" in sol.stats["route_enumeration"]
    _check_against(sol, brute)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"seed{c['seed']}")
def test_mip_route_cap_falls_back_to_the_arc_model(case):
    """A cap of one route skips mip's route model; the arc model still gives a right answer."""
    ci = _instance(**case)
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0))
    sol = MipSolver(max_route_columns=1).solve(ci, Budget(time_limit_s=20.0), seed=0)
    route_phases = [ph for ph in sol.stats["phases"] if ph["timing"] == "routes"]
    assert all("skipped" in ph for ph in route_phases)
    assert sol.stats["model"] == "arc MILP (HiGHS)"
    _check_against(sol, brute)


def test_enumeration_raises_at_its_label_cap_and_its_deadline():
    """``enumerate_columns`` stops as it grows: past ``max_labels`` labels, or when the clock says so."""
    ci = _instance(**CASES[0])
    full = enumerate_columns(ci, 0, math.inf, lambda: False)
    assert len(full) > 3
    with pytest.raises(TooManyLabels, match="labels"):
        enumerate_columns(ci, 0, math.inf, lambda: False, max_labels=3)
    with pytest.raises(TooManyLabels, match="routes"):
        enumerate_columns(ci, 0, math.inf, lambda: False, max_columns=1)
    with pytest.raises(TooManyLabels, match="deadline"):
        enumerate_columns(ci, 0, math.inf, lambda: True)


def test_cpsat_refuses_a_circuit_model_above_its_arc_cap(monkeypatch):
    """Above :data:`MAX_CIRCUIT_ARCS` nothing is built: the rule plan comes back as feasible, at once."""
    ci = _instance(seed=5, num_tasks=16, num_agvs=2)
    monkeypatch.setattr(cpsat, "MAX_CIRCUIT_ARCS", 100)
    t0 = time.monotonic()
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=600.0), seed=0)
    assert time.monotonic() - t0 < 60.0  # a guard only: without the cap this is a 600 s search
    assert sol.stats["cp_status"] == "NOT_RUN"
    assert "above the cap" in sol.stats["circuit_skipped"]
    assert sol.status == "feasible" and sol.stats["schedule_from"] == "rule"


def test_cpsat_build_checks_its_deadline():
    """A deadline already past stops the circuit model's build (no model, no search, the rule plan)."""
    ci = _instance(seed=6, num_tasks=6, num_agvs=2)
    with pytest.raises(BuildStopped):
        CircuitModel(ci, math.inf, True, True, None, deadline=time.monotonic() - 1.0)


_MEASURE = (
    "import json, resource, subprocess, sys, time\n"
    "t0 = time.monotonic()\n"
    "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
    "wall = time.monotonic() - t0\n"
    "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
    "print(json.dumps({'rc': p.returncode, 'wall': wall, 'rss_kb': rss, 'out': p.stdout, 'err': p.stderr}))\n"
)
"""A wrapper process whose only child is the CLI, so RUSAGE_CHILDREN is that child's peak RSS."""


def _measured_solve(path: Path, solver: str, limit: str, guard_s: float) -> dict:
    cmd = [sys.executable, "-c", _MEASURE, sys.executable, "-m", "hybrid_sched.cli", "solve", str(path),
           "--solver", solver, "--time-limit", limit, "--seed", "0"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=guard_s, check=False)
    assert done.returncode == 0, done.stderr
    res = json.loads(done.stdout)
    res["doc"] = json.loads(res["out"]) if res["out"].strip() else {}
    return res


@pytest.mark.parametrize("solver", ["cpsat", "mip", "hybrid"])
def test_repro_returns_within_the_clock_and_1gb(solver, tmp_path):
    """The hard-balance repro at --time-limit 2: back within 1.1 T + 1 = 3.2 s, under 1 GB, exit 0.

    The solver's own runtime stays within T. On a machine so loaded that the interpreter start
    and the imports alone pass 3.2 s, the wall bound is 1.5 times what the same solver costs on a
    one-task instance just before, plus 0.5 s: that instance has nothing to search, so its wall
    is the start-up, imports and output of the command at the present load (an overrun of the
    solver itself, like the 100 s of the bug, still fails).
    """
    one = json.loads(REPRO.read_text())
    one["tasks"] = one["tasks"][:1]
    trivial = tmp_path / "one-task.json"
    trivial.write_text(json.dumps(one))
    baseline = _measured_solve(trivial, solver, "2", guard_s=120.0)
    res = _measured_solve(REPRO, solver, "2", guard_s=120.0)
    assert res["rc"] == 0, res["err"]
    assert res["doc"]["runtime_s"] <= 2.0
    assert res["wall"] <= max(1.1 * 2 + 1, 1.5 * baseline["wall"] + 0.5), (res["wall"], baseline["wall"])
    assert res["rss_kb"] < RSS_CAP_KB, res["rss_kb"]
    assert res["doc"]["status"] in ("optimal", "feasible")
    assert res["doc"]["objective"] >= 244.277 - 1e-3  # the proven optimum (mip and cpsat agree)


@pytest.mark.parametrize("solver,num_tasks", [("cpsat", 10), ("mip", 10), ("brute", 6), ("hybrid", 10)])
def test_huge_time_limit_returns_after_the_proof(solver, num_tasks, tmp_path):
    """--time-limit 1e9: the solver stops at its proof (a guard of 300 s, never reached when it does)."""
    path = tmp_path / "inst.json"
    cfg = GeneratorConfig(num_tasks=num_tasks, num_agvs=3 if num_tasks == 10 else 2, seed=3)
    path.write_text(json.dumps(generate_instance(cfg)))
    res = _measured_solve(path, solver, "1e9", guard_s=300.0)
    assert res["rc"] == 0, res["err"]
    assert res["doc"]["status"] == "optimal"
    assert res["doc"]["bound"] == pytest.approx(res["doc"]["objective"], rel=1e-5)


@pytest.mark.parametrize("solver", ["ls", "ga", "routing"])
def test_heuristics_end_when_nothing_is_left_to_do(solver):
    """No proof to wait for: with a limit far beyond need, ls, ga and routing end on their stall rule.

    (A stop that only the clock could give would take the whole 300 s and fail the stop_reason.)
    """
    from solvers import get_solver

    cfg = GeneratorConfig(num_tasks=6, num_agvs=2, seed=5)
    ci = compile_instance(parse_instance(generate_instance(cfg), "six"))
    sol = get_solver(solver).solve(ci, Budget(time_limit_s=300.0, workers=1), seed=0)
    assert sol.stats["stop_reason"] == "stall", sol.stats.get("stop_reason")
    assert sol.status == "feasible"
