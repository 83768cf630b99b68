"""The hybrid solver (policy proposals, QP repair, CP-SAT LNS) and its QP repair."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from rl.checkpoint import CheckpointError
from rl.hybrid import HybridSolver
from rl.repair_qp import repair_allocation, routes_from_allocation
from rl.sampling import SamplerSpec, sample_pool
from solvers import Budget, get_solver
from solvers.brute import BruteForceSolver
from solvers.incumbent import Incumbent
from solvers.lns import lns_move, pick_neighbourhood, sub_instance
from solvers.rule import dispatch_shortest_first

ROOT = Path(__file__).resolve().parents[2]
TINY = sorted((ROOT / "instances" / "tiny").glob("tiny-*.json"))
SMALL = ROOT / "instances" / "small" / "small-05-wh12x16-t12a4-return.json"


def _checked(ci, sol):
    assert sol.evaluation is not None and sol.evaluation.num_unserved == 0
    check = check_solution(ci, solution_to_dict(ci, sol, paths=False))
    assert not check.problems, check.problems
    if sol.status == "optimal":
        assert sol.bound is not None and sol.bound <= sol.objective + 1e-6 * max(1.0, abs(sol.objective))
    else:
        assert sol.bound is None
        assert (sol.status == "feasible") == sol.evaluation.is_valid


@pytest.fixture(scope="module")
def pool():
    return sample_pool(21, 3, SamplerSpec(task_range=(8, 14), agv_range=(3, 5), source="mix"))


# ------------------------------------------------------------------ QP repair
def test_repair_qp_relaxation_holds(pool):
    """X rows sum to 1 within [0, 1]; the zeta-balance rows of the relaxation hold; the rounding is X's argmax."""
    rng = np.random.default_rng(0)
    for ci in pool:
        n, m = ci.num_tasks, ci.num_agvs
        for p in (rng.random((n, m)), np.eye(m)[np.zeros(n, dtype=int)]):  # random, and everything on AGV 0
            res = repair_allocation(ci, p, due_rows=False)
            assert res.x.shape == (n, m)
            assert np.allclose(res.x.sum(axis=1), 1.0, atol=1e-6)
            assert res.x.min() >= 0.0 and res.x.max() <= 1.0
            zeta = ci.instance.constraints.zeta
            workload = np.asarray(ci.available_at) + (res.work * res.x).sum(axis=0)
            assert np.allclose(workload, res.workload)
            assert np.all(res.balance_slack <= 1e-4 * res.work.mean())
            assert workload.max() <= zeta * workload.mean() + 1e-3 * res.work.mean()
            assert np.array_equal(res.allocation, res.x.argmax(axis=1))
        # All tasks pushed onto AGV 0: the balance rows must move work elsewhere.
        res = repair_allocation(ci, np.eye(m)[np.zeros(n, dtype=int)], due_rows=False)
        assert res.x[:, 1:].sum() > 0.5


def test_repair_qp_due_rows_and_inputs(pool):
    ci = pool[0]
    n, m = ci.num_tasks, ci.num_agvs
    res = repair_allocation(ci, np.full((n, m), 1.0 / m))
    assert np.allclose(res.x.sum(axis=1), 1.0, atol=1e-6)
    assert res.due_slack.shape[0] == m and np.all(res.due_slack >= 0)
    with pytest.raises(ValueError, match="p: expected shape"):
        repair_allocation(ci, np.ones((n + 1, m)))
    with pytest.raises(ValueError, match="p: entries"):
        repair_allocation(ci, -np.ones((n, m)))


def test_repair_qp_slack_prices_trade_balance_against_the_proposal(pool):
    """A free balance slack lets X stay on the proposal; a priced one moves work (the multipliers' lever)."""
    ci = pool[0]
    n, m = ci.num_tasks, ci.num_agvs
    p = np.eye(m)[np.zeros(n, dtype=int)]  # everything on AGV 0
    free = repair_allocation(ci, p, due_rows=False, slack_prices=(0.0, 0.0))
    priced = repair_allocation(ci, p, due_rows=False)
    assert free.balance_slack.sum() > priced.balance_slack.sum() + 1e-3
    assert np.abs(free.x - p).sum() < np.abs(priced.x - p).sum()
    with pytest.raises(ValueError, match="slack_prices"):
        repair_allocation(ci, p, slack_prices=(-1.0, 1.0))


def test_repair_qp_due_thresholds_are_thinned():
    from rl.repair_qp import _due_thresholds

    due = np.array([5.0, 1.0, 3.0, np.inf, 3.0, 9.0, 7.0, 2.0])
    assert np.array_equal(_due_thresholds(due, 10), [1.0, 2.0, 3.0, 5.0, 7.0, 9.0])
    thin = _due_thresholds(due, 3)
    assert len(thin) == 3 and thin[0] == 1.0 and thin[-1] == 9.0


def test_routes_from_allocation_orders_by_key():
    routes = routes_from_allocation(np.array([1, 0, 1, 0]), np.array([3.0, 2.0, 1.0, 0.5]), 3)
    assert routes == ((3, 1), (2, 0), ())


def test_sub_instance_times_like_the_full_instance(pool):
    """A sub-instance of some AGVs and their tasks times those routes exactly as the full instance does."""
    ci = pool[1]
    routes = dispatch_shortest_first(ci)
    full = evaluate(ci, routes)
    agvs = [0, ci.num_agvs - 1]
    tasks = sorted(j for a in agvs for j in routes[a])
    sub = sub_instance(ci, agvs, tasks)
    ev = evaluate(sub, [tuple(tasks.index(j) for j in routes[a]) for a in agvs])
    assert np.allclose(ev.agv_finish, np.asarray(full.agv_finish)[agvs])
    assert np.allclose(ev.completion, np.asarray(full.completion)[tasks])
    # A fixed prefix: the AGV starts where and when its prefix ends; the suffix is timed the same.
    a = max(range(ci.num_agvs), key=lambda b: len(routes[b]))
    keep = len(routes[a]) // 2
    assert keep >= 1
    last = routes[a][keep - 1]
    suffix = list(routes[a][keep:])
    sub = sub_instance(ci, [a], suffix, [(int(ci.delivery[last]), float(full.completion[last]), 0.0)])
    ev = evaluate(sub, [tuple(range(len(suffix)))])
    assert np.allclose(ev.completion, np.asarray(full.completion)[suffix])


# ---------------------------------------------------------------- the solver
def test_registered():
    assert type(get_solver("hybrid")).__name__ == "HybridSolver"


def test_tiny_never_beats_brute_never_worse_than_rule():
    solver_cls = HybridSolver
    for path in TINY[:5]:
        ci = load_instance(path)
        sol = solver_cls(samples=4).solve(ci, Budget(time_limit_s=1.0), seed=1)
        _checked(ci, sol)
        rule = evaluate(ci, dispatch_shortest_first(ci))
        assert (sol.evaluation.is_valid, -sol.objective) >= (rule.is_valid, -rule.objective)
        brute = BruteForceSolver().solve(ci, Budget(time_limit_s=20.0))
        if brute.status == "optimal":
            assert sol.objective >= brute.objective - 1e-6 * max(1.0, abs(brute.objective))
        if sol.status == "optimal":  # only from CP-SAT's proof on the whole instance
            assert brute.status == "optimal" and sol.objective == pytest.approx(brute.objective, rel=1e-6)
            assert sol.stats["stop_reason"] == "optimal" and sol.stats["full"]["status"] == "optimal"


def test_small_within_two_seconds_and_not_worse_than_rule():
    """Under a 2 s budget: a schedule the checker accepts, never worse than the rule's.

    (Wall time is measured by benchmark commands, not asserted here.)
    """
    ci = load_instance(SMALL)
    budget = Budget(time_limit_s=2.0)
    sol = HybridSolver().solve(ci, budget, seed=0)
    _checked(ci, sol)
    assert sol.objective <= sol.stats["rule_objective"] + 1e-9


def test_proposals_and_qp_run_once_the_model_is_loaded(pool):
    """With the model loaded, the rollouts and the QP candidate are made and recorded."""
    solver = get_solver("hybrid-qp", samples=4, mip=False)  # the policy at every limit; CP-SAT: <= 14 tasks go to it
    solver.load()
    ci = pool[2]
    sol = solver.solve(ci, Budget(time_limit_s=3.0), seed=0)
    _checked(ci, sol)
    assert sol.stats["rl"]["finished"] >= 1
    assert sol.objective <= sol.stats["rl"]["best_objective"] + 1e-9
    assert sol.stats["qp"]["status"].startswith("solved")
    assert not sol.stats["errors"]


def test_bad_checkpoint_falls_back(pool, tmp_path):
    """A checkpoint that cannot load is recorded in stats; the schedule is still valid and no worse than the rule."""
    ci = pool[0]
    # the policy at every limit; <= 14 tasks with CP-SAT: no policy
    solver = get_solver("hybrid-nomip", checkpoint=tmp_path / "missing")
    with pytest.raises(CheckpointError, match="does not exist"):
        solver.load()
    sol = solver.solve(ci, Budget(time_limit_s=3.0), seed=0)  # the policy stage's share fits its loading
    _checked(ci, sol)
    assert sol.objective <= sol.stats["rule_objective"] + 1e-9
    assert any("model load" in e for e in sol.stats["errors"])


def test_constructor_checks_arguments():
    with pytest.raises(ValueError, match="samples"):
        HybridSolver(samples=-1)
    with pytest.raises(ValueError, match="neighbourhood"):
        HybridSolver(neighbourhood=0)
    with pytest.raises(ValueError, match="free_tasks"):
        HybridSolver(free_tasks=0)
    with pytest.raises(ValueError, match="strategies"):
        HybridSolver(strategies=("latest", "nearest"))


# ------------------------------------------------------------ the pipeline
VARIANTS = {"hybrid": (False, False, True, True, True), "hybrid-qp": (True, True, True, True, True),
            "hybrid-nopolicy": (False, False, True, True, True),
            "hybrid-policy": (True, False, True, True, True), "hybrid-rl": (True, False, False, False, True),
            "hybrid-rl-qp": (True, True, False, False, True), "hybrid-rl-mip": (True, False, False, True, True),
            "hybrid-nols": (True, True, False, True, True), "hybrid-nomip": (True, False, True, False, True),
            "hybrid-norouting": (False, False, True, True, False)}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_variants_are_registered_with_their_switches(name):
    solver = get_solver(name)
    assert solver.name == name
    assert (solver.use_policy, solver.use_qp, solver.use_ls, solver.use_mip, solver.use_routing) == VARIANTS[name]


def test_policy_start_only_at_short_limits_per_task():
    """hybrid-policy takes the policy's greedy rollout as a start at most POLICY_MAX_S_PER_TASK seconds per task
    (and then no batch: POLICY_SHARE), hybrid-nomip at any limit, hybrid and hybrid-nopolicy never; every plan
    stays valid."""
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.generate import GeneratorConfig, generate_instance
    from hybrid_sched.instance import parse_instance
    from rl.hybrid import POLICY_MAX_S_PER_TASK

    ci = compile_instance(parse_instance(generate_instance(GeneratorConfig(num_tasks=20, num_agvs=3, seed=5))))
    short = POLICY_MAX_S_PER_TASK * ci.num_tasks  # the longest limit with the policy: 2 s here
    for name, limit, runs in (("hybrid-policy", short, True), ("hybrid-policy", short + 0.5, False),
                              ("hybrid-nomip", short + 0.5, True), ("hybrid", short, False),
                              ("hybrid-nopolicy", short, False)):
        sol = get_solver(name).solve(ci, Budget(time_limit_s=limit), seed=0)
        _checked(ci, sol)
        rl = sol.stats.get("rl", {})
        if not runs:
            assert "finished" not in rl
            if name == "hybrid-policy":
                assert "per task" in rl["skipped"]
            continue
        assert rl["finished"] >= 1 and rl["greedy_objective"] is not None, (name, rl)
        assert rl["samples"] == 0 and rl["starts"] == 0  # the greedy rollout alone
        assert sol.objective <= min(rl["best_objective"], sol.stats["rule_objective"]) + 1e-9


def test_routing_stage_runs_when_its_insertion_fits_and_is_skipped_otherwise():
    """The routing stage gives a valid plan within its share, and says why when the insertion would not fit."""
    import time

    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.generate import GeneratorConfig, generate_instance
    from hybrid_sched.instance import parse_instance

    ci = compile_instance(parse_instance(generate_instance(GeneratorConfig(num_tasks=30, num_agvs=4, seed=3))))
    solver = HybridSolver()
    stats: dict = {}
    t = time.monotonic()
    routes = solver._routing(ci, Budget(time_limit_s=2.0), 0, stats)
    assert routes is not None and evaluate(ci, routes).is_valid, stats
    assert time.monotonic() - t < 2.0 * 0.8 + 1.0  # its share of the budget, and OR-Tools' start-up
    assert stats["routing"]["start"] == "LOCAL_CHEAPEST_COST_INSERTION"
    stats = {}
    assert solver._routing(ci, Budget(time_limit_s=0.5), 0, stats) is None
    assert "insertion needs" in stats["routing"]["skipped"]


def test_policy_only_variant_runs_no_search(pool):
    """hybrid-rl returns the best rollout (or the rule): no QP, no local search, no CP-SAT."""
    ci = pool[0]
    sol = get_solver("hybrid-rl", samples=4).solve(ci, Budget(time_limit_s=1.5), seed=0)
    _checked(ci, sol)
    assert "qp" not in sol.stats and "ls" not in sol.stats and "full" not in sol.stats
    assert all(rec["tries"] == 0 for rec in sol.stats["lns"].values())
    assert sol.stats["best_source"] in ("rl", "rule")
    if sol.stats["rl"].get("finished"):
        assert sol.objective <= sol.stats["rl"]["best_objective"] + 1e-9


def test_hard_constraints_kept_when_satisfiable():
    """Hard balance / hard deadlines: a valid schedule whenever CP-SAT finds one."""
    from solvers.cpsat import CpSatSolver

    for path in TINY:
        ci = load_instance(path)
        con = ci.instance.constraints
        if con.balance != "hard" and con.deadlines != "hard":
            continue
        ref = CpSatSolver().solve(ci, Budget(time_limit_s=3.0), seed=0)
        sol = HybridSolver(samples=2).solve(ci, Budget(time_limit_s=1.5), seed=0)
        if ref.status == "infeasible":
            assert sol.status in ("infeasible", "unknown")
            continue
        _checked(ci, sol)
        if ref.status in ("optimal", "feasible"):
            assert sol.evaluation.is_valid, (path.name, sol.evaluation.violations)


def _medium_instance():
    pool = sample_pool(5, 1, SamplerSpec(task_range=(24, 24), agv_range=(4, 4), source="mix"))
    return pool[0]


def test_lns_runs_on_larger_instances_and_never_loses():
    """Above FULL_MAX_TASKS: CP-SAT LNS moves are tried (hinted sub-solves); never worse than the rule."""
    ci = _medium_instance()
    assert ci.num_tasks > 14
    sol = get_solver("hybrid-rl-mip", samples=2).solve(ci, Budget(time_limit_s=3.0), seed=0)
    _checked(ci, sol)
    assert sum(rec["tries"] for rec in sol.stats["lns"].values()) >= 1
    assert sol.objective <= sol.stats["rule_objective"] + 1e-9
    assert not sol.stats["errors"]


def test_lns_move_never_accepts_a_worse_plan(pool):
    """One LNS move (solvers.lns): the incumbent only improves."""
    ci = _medium_instance()
    best = Incumbent()
    best.offer(ci, dispatch_shortest_first(ci), "rule")
    before = best.ev.objective
    rng = np.random.default_rng(0)
    for strategy in ("latest", "random"):
        agvs, keep = pick_neighbourhood(strategy, ci, best, None, 2, 6, rng)
        assert len(agvs) == 2 and all(0 <= keep[a] <= len(best.routes[a]) for a in agvs)
        freed = sum(len(best.routes[a]) - keep[a] for a in agvs)
        assert freed <= 6 + 2
        lns_move(ci, agvs, keep, best, 1.0, Budget(time_limit_s=5.0), 0, strategy)
        assert best.ev.objective <= before + 1e-9
        before = best.ev.objective


def test_multiplier_weights():
    from rl.hybrid import multiplier_weights

    assert multiplier_weights(None) == (1.0, 1.0)
    assert multiplier_weights({"multipliers": {"lambda": [0.0, 0.0, 0.0],
                                               "constraints": ["balance", "tardiness", "range"]}}) == (1.0, 1.0)
    bal, due = multiplier_weights({"multipliers": {"lambda": [10.0, 100.0, 0.0],
                                                   "constraints": ["balance", "tardiness", "range"]}})
    assert bal < 1.0 < due and bal + due == pytest.approx(2.0)


def test_deterministic_nomip_ends_on_its_batch_caps_not_the_clock():
    """``Budget(deterministic=True)``: every local-search slice stops on its batch cap, on the real clock too.

    The limit is far beyond what the caps need (a few seconds on 5 tasks), so the
    runs end by ``iterations`` and give the same plan whatever the machine's load.
    """
    ci = load_instance(ROOT / "tests" / "data" / "spec_examples" / "ex-012-hard-balance.json")
    runs = [get_solver("hybrid-nomip").solve(ci, Budget(time_limit_s=120.0, workers=1, deterministic=True), seed=3)
            for _ in range(2)]
    assert [r.stats["stop_reason"] for r in runs] == ["iterations", "iterations"]
    assert runs[0].routes == runs[1].routes and runs[0].objective == runs[1].objective


def test_model_dir_selects_the_checkpoint(tmp_path):
    """``solve --solver hybrid --model DIR`` reaches the solver as ``model_dir``: a run folder's model, or a refusal."""
    import shutil

    from hybrid_sched.errors import InputError
    from rl.hybrid import DEFAULT_CHECKPOINT

    run = tmp_path / "run"
    run.mkdir()
    for suffix in (".safetensors", ".json"):
        shutil.copy(DEFAULT_CHECKPOINT.with_suffix(suffix), run / f"model{suffix}")
    assert HybridSolver(model_dir=run).checkpoint == run / "model"
    with pytest.raises(InputError):
        HybridSolver(model_dir=tmp_path / "empty-folder-that-is-not-there")
