"""The rl solver: valid, honestly labelled schedules within the budget, from a safetensors checkpoint."""

from __future__ import annotations

from pathlib import Path

import pytest

from hybrid_sched.instance import load_instance
from hybrid_sched.solution import check_solution, solution_to_dict
from rl.sampling import SamplerSpec, sample_pool
from rl.solver import DEFAULT_CHECKPOINT, RlSolver
from rl.train import args_from_dict, train
from solvers import Budget, get_solver

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md


@pytest.fixture(scope="module", params=["v1", "v2", "v2r"])
def tiny_checkpoint(tmp_path_factory, request):
    """A one-update model (any weights will do: the solver must stay valid whatever the policy)."""
    out = tmp_path_factory.mktemp("rl") / "run"
    args = args_from_dict({"features": request.param, "total_timesteps": 48, "num_envs": 2, "num_steps": 24,
                           "num_minibatches": 2, "update_epochs": 1, "pool_size": 4, "eval_every": 0,
                           "d_model": 16, "num_heads": 2,
                           "num_layers": 1, "max_agvs": 5, "max_tasks": 12, "task_max": 6, "agv_max": 3,
                           "sampler": "builtin", "bc_steps": 64, "bc_epochs": 1})
    return train(args, out, progress=False)


def _instances():
    cis = sample_pool(11, 4, SamplerSpec(task_range=(3, 14), agv_range=(1, 5), source="mix"))
    if EXAMPLES.is_dir():
        cis += [load_instance(p) for p in sorted(EXAMPLES.glob("ex-*.json"))[:8] if "expected" not in p.name]
    return cis


@pytest.mark.parametrize("samples", [0, 8])
def test_solutions_pass_check_solution(tiny_checkpoint, samples):
    """Every schedule passes check_solution with no problems; feasible iff valid, never optimal."""
    solver = RlSolver(checkpoint=tiny_checkpoint, samples=samples)
    for ci in _instances():
        sol = solver.solve(ci, Budget(time_limit_s=5.0), seed=3)
        assert sol.status in ("feasible", "unknown")
        assert sol.evaluation is not None and sol.evaluation.num_unserved == 0
        assert (sol.status == "feasible") == sol.evaluation.is_valid
        check = check_solution(ci, solution_to_dict(ci, sol, paths=False))
        assert not check.problems, check.problems
        if samples:
            assert sol.objective <= sol.stats["greedy_objective"] + 1e-9


def test_larger_instance_than_training_padding(tiny_checkpoint):
    """The attention policy serves more tasks and AGVs than the training padding (12 tasks here)."""
    ci = sample_pool(12, 1, SamplerSpec(task_range=(16, 16), agv_range=(6, 6), source="builtin"))[0]
    sol = RlSolver(checkpoint=tiny_checkpoint, samples=2).solve(ci, Budget(time_limit_s=5.0))
    assert sol.evaluation.num_unserved == 0


def test_registry_and_shipped_model():
    """'rl' is registered and the shipped default checkpoint solves an example within its budget."""
    assert DEFAULT_CHECKPOINT.with_suffix(".safetensors").stat().st_size < 5 * 2**20
    solver = get_solver("rl")
    ci = sample_pool(13, 1, SamplerSpec(task_range=(10, 10), agv_range=(3, 3), source="paper"))[0]
    sol = solver.solve(ci, Budget(time_limit_s=3.0), seed=0)
    assert sol.solver == "rl" and sol.status in ("feasible", "unknown")
    assert not check_solution(ci, solution_to_dict(ci, sol, paths=False)).problems


@pytest.mark.parametrize("margin, expected", [(1e-9, 6), (1e9, 0)])
def test_samples_sized_to_the_time_left(tiny_checkpoint, monkeypatch, margin, expected):
    """The sampled batch holds as many rollouts as k * SAMPLE_MARGIN greedy times fit in what is left."""
    import rl.solver

    monkeypatch.setattr(rl.solver, "SAMPLE_MARGIN", margin)
    ci = _instances()[0]
    sol = RlSolver(checkpoint=tiny_checkpoint, samples=6, starts=0).solve(ci, Budget(time_limit_s=30.0), seed=1)
    assert sol.stats["samples_run"] == expected
    assert sol.stats["rollouts_finished"] == 1 + expected


def test_multi_start_never_worse_than_greedy(tiny_checkpoint):
    """Multi-start rollouts (starts x augmentations, one batch) run, and the kept plan ranks no lower than the
    greedy one by plan_key (deterministic budget: every rollout runs)."""
    from hybrid_sched.evaluator import evaluate, plan_key
    from rl.decode import decode
    from rl.np_policy import load_policy

    agent, cfg = load_policy(tiny_checkpoint)
    for ci in _instances()[:4]:
        sol = RlSolver(checkpoint=tiny_checkpoint, samples=0, starts=4, augments=3).solve(
            ci, Budget(time_limit_s=30.0, deterministic=True), seed=0)
        assert sol.stats["multi_start_rollouts"] == min(4, ci.num_tasks) * 3 - 1
        greedy = decode(agent, [ci], cfg, greedy=True)[0]
        assert plan_key(sol.evaluation) <= plan_key(evaluate(ci, greedy.routes))


def test_model_dir_is_a_run_folder(tiny_checkpoint, tmp_path):
    """model_dir takes a train run folder (its model.*); a folder without one is refused, naming it."""
    from hybrid_sched.errors import InputError

    sol = get_solver("rl", model_dir=tiny_checkpoint.parent, samples=0).solve(_instances()[0], Budget(5.0))
    assert sol.stats["checkpoint"] == str(tiny_checkpoint)
    with pytest.raises(InputError, match="model.safetensors"):
        RlSolver(model_dir=tmp_path)


def test_range_limited_instances_get_masked_rollouts_too():
    """range_masks (rl-rangemask): with range limits, a second greedy rollout and every other sampled batch keep to
    the feasibility masks, and the plan kept ranks no lower than either greedy rollout; without range limits, or
    in the default rl, nothing changes."""
    import dataclasses

    from hybrid_sched.evaluator import evaluate, plan_key
    from rl.decode import decode
    from rl.np_policy import load_policy

    root = Path(__file__).resolve().parents[2] / "instances" / "tuning" / "small-range"
    ci = load_instance(sorted(root.glob("*.json"))[0])
    agent, cfg = load_policy(DEFAULT_CHECKPOINT)
    masked = dataclasses.replace(cfg, feasibility_masks=True, range_mask=True)
    sol = RlSolver(samples=0, starts=0, range_masks=True).solve(ci, Budget(time_limit_s=30.0, deterministic=True),
                                                                 seed=0)
    assert sol.stats["range_masked_samples"] == 0 and sol.stats["rollouts_finished"] == 2
    for config in (cfg, masked):
        assert plan_key(sol.evaluation) <= plan_key(evaluate(ci, decode(agent, [ci], config, greedy=True)[0].routes))
    sol = get_solver("rl-rangemask").solve(ci, Budget(time_limit_s=3.0), seed=0)
    assert sol.stats["range_masked_samples"] > 0 and sol.stats["sample_batches"] >= 2
    sol = get_solver("rl").solve(ci, Budget(time_limit_s=3.0), seed=0)  # off by default
    assert sol.stats["range_masked_samples"] is None
    plain = _instances()[0]
    assert not any(d < float("inf") for d in plain.max_distance)
    sol = RlSolver(samples=0, range_masks=True).solve(plain, Budget(time_limit_s=3.0), seed=0)
    assert sol.stats["range_masked_samples"] is None
