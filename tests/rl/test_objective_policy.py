"""The objective-aware policy (features v2): what it observes, numpy == torch, multi-start and augmentation
decoding, training on a user's source, and `train --source` / `solve --model` on the command line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from hybrid_sched.cli import main as cli_main
from hybrid_sched.compiled import compile_instance
from hybrid_sched.errors import InputError
from hybrid_sched.evaluator import evaluate
from rl.config import PolicyConfig
from rl.decode import Rollouts, decode
from rl.env import DispatchVectorEnv, EnvConfig
from rl.features import static_features, transform_xy
from rl.np_objective import NumpyObjectiveAgent
from rl.policy import ObjectiveAgent, obs_to_tensors
from rl.sampling import SamplerSpec, sample_pool, source_pool
from rl.train import args_from_dict, train

CFG = EnvConfig(max_agvs=5, max_tasks=12, features="v2", reward_scale=1.0)
TINY = {"features": "v2", "sampler": "wide", "structured_reward": False, "terminal_reward": True,
        "dynamic_penalty": False, "total_timesteps": 96, "num_envs": 4, "num_steps": 24, "num_minibatches": 2,
        "update_epochs": 2, "pool_size": 6, "eval_every": 0, "d_model": 16, "num_heads": 2, "num_layers": 1,
        "max_agvs": 5, "max_tasks": 12, "task_max": 8, "agv_max": 3, "torch_threads": 1}


@pytest.fixture(scope="module")
def pool():
    return sample_pool(5, 8, SamplerSpec((3, 10), (2, 4), "wide"))


def _variant(ci, objective=None, constraints=None):
    inst = ci.instance
    inst = dataclasses.replace(inst, objective=dataclasses.replace(inst.objective, **(objective or {})),
                               constraints=dataclasses.replace(inst.constraints, **(constraints or {})))
    return compile_instance(inst, inst.name)


@pytest.mark.parametrize("objective, constraints", [
    ({"makespan": 0.0, "mean_completion": 1.0}, None), ({"distance": 0.5}, None), ({"k": 2.5}, None),
    ({"alpha": 4.0}, None), (None, {"balance": "hard"}), (None, {"deadlines": "off"}), (None, {"mu": 7.0}),
    (None, {"zeta": 1.9}), (None, {"return_to_start": True}), (None, {"a": 2.0}), (None, {"b": 2.0})])
def test_static_features_carry_every_objective_setting(pool, objective, constraints):
    """Changing one objective weight or constraint mode changes the global static features (the policy sees it)
    and leaves the task and AGV features of the same instance alone."""
    from rl.env import pack, stack

    ci = _variant(pool[0], {"makespan": 1.0, "mean_completion": 0.0, "distance": 0.0, "k": 1.0, "alpha": 1.0},
                  {"balance": "soft", "deadlines": "soft", "return_to_start": False, "mu": 100.0, "a": 1.0,
                   "b": 1.0, "zeta": 1.5})
    base = static_features(stack([pack(ci, CFG, rule=False)]))
    other = static_features(stack([pack(_variant(ci, objective, constraints), CFG, rule=False)]))
    assert not np.array_equal(base["glob_s"], other["glob_s"])
    if objective is None or "k" not in objective and "alpha" not in objective:
        assert np.array_equal(base["agv_s"], other["agv_s"])


@pytest.mark.parametrize("d_model, heads, layers", [(16, 2, 1), (32, 4, 2)])
def test_numpy_actor_equals_torch(pool, d_model, heads, layers):
    """NumpyObjectiveAgent.logits == ObjectiveAgent.logits (atol 1e-4) along rollouts, with and without shared
    (grouped) encodings, and the encoding cache gives the same logits as a fresh encoding."""
    torch.manual_seed(d_model)
    cfg = PolicyConfig(d_model=d_model, num_heads=heads, num_layers=layers, arch="v2")
    agent = ObjectiveAgent(cfg)
    np_agent = NumpyObjectiveAgent({k: v.detach().numpy() for k, v in agent.state_dict().items()}, cfg)
    env = DispatchVectorEnv(pool, 6, config=CFG)
    obs, info = env.reset(seed=1, options={"augment": [0, 1, 5, 8, 13, 0]})
    for _ in range(15):
        mask = info["action_mask"]
        with torch.no_grad():
            ref, _ = agent.logits(obs_to_tensors(obs), torch.as_tensor(mask))
            grouped, _ = agent.logits(obs_to_tensors(obs), torch.as_tensor(mask),
                                      group=torch.as_tensor(env.slot_aug * 100 + env.slot_instance))
        got = np_agent.logits(obs, mask)
        fresh = NumpyObjectiveAgent({k: v.detach().numpy() for k, v in agent.state_dict().items()}, cfg)
        assert np.allclose(np.where(mask, got, 0), np.where(mask, ref.numpy(), 0), atol=1e-4)
        assert np.allclose(grouped.numpy(), ref.numpy(), atol=1e-5)
        assert np.allclose(np.where(mask, fresh.logits(obs, mask), 0), np.where(mask, got, 0), atol=1e-5)
        assert (got.argmax(1) == ref.numpy().argmax(1)).all()
        obs, _, _, _, info = env.step(got.argmax(1))


def test_augmentation_keeps_timing_and_moves_positions(pool):
    """An augmented slot shows reflected positions, and the same actions give the same objective
    (timing never reads positions); AGV tie orders change which AGV decides first."""
    ci = pool[0]
    env = DispatchVectorEnv([ci], 3, config=CFG)
    obs, info = env.reset(seed=0, options={"augment": [0, 3, 12]})
    assert np.allclose(obs["task_s"][1, :, 0:2], transform_xy(obs["task_s"][0, :, 0:2], 3) * obs["task_s"][0, :, 11:12])
    done = np.zeros(3, dtype=bool)
    objective = [None] * 3
    while not done.all():
        act = np.where(done, 0, np.argmax(info["action_mask"][:, :-1], axis=1))
        act = np.where(info["action_mask"][np.arange(3), act], act, np.argmax(info["action_mask"], axis=1))
        obs, _, term, _, info = env.step(act)
        for r in np.flatnonzero(term & ~done):
            objective[r] = info["final_info"]["objective"][r]
        done |= term
    assert objective[0] == pytest.approx(objective[1])
    order = np.random.default_rng(12).permutation(ci.num_agvs)
    avail = ci.available_at
    if np.all(avail == avail[0]) and ci.num_agvs > 1:
        env.reset(seed=0, options={"augment": [0, 0, 12]})
        assert env.dyn["decider"][2] == int(np.argmin(order))


def test_multi_start_rows_take_distinct_first_decisions(pool):
    """The starts of one augmentation open with distinct tasks (the policy's best, second best, ...)."""
    cfg = PolicyConfig(d_model=16, num_heads=2, num_layers=1, arch="v2")
    agent = ObjectiveAgent(cfg)
    np_agent = NumpyObjectiveAgent({k: v.detach().numpy() for k, v in agent.state_dict().items()}, cfg)
    ci = max(pool, key=lambda c: c.num_tasks)
    plan = Rollouts.plan(True, 0, starts=4, augments=2)
    assert len(plan) == 8 and plan.start.tolist() == [-1, 1, 2, 3, 0, 1, 2, 3]
    from rl.decode import _numpy_chooser

    env = DispatchVectorEnv([ci], len(plan), config=CFG, rewards=False)
    obs, info = env.reset(options={"instances": np.zeros(len(plan), dtype=int), "augment": plan.augment})
    first = _numpy_chooser(np_agent, plan.greedy, 0, plan.start)(obs, info["action_mask"])
    assert len(set(first[:4].tolist())) == 4 and len(set(first[4:].tolist())) == 4
    best = decode(np_agent, [ci], CFG, greedy=True, starts=4, augments=2)[0]
    greedy = decode(np_agent, [ci], CFG, greedy=True)[0]
    assert best.finished == 8
    assert (best.violations, best.objective) <= (greedy.violations, greedy.objective)
    assert best.objective == pytest.approx(evaluate(ci, best.routes).objective)


def test_source_config_and_folder(tmp_path):
    """A generator configuration draws its choices and ranges; a folder gives its files; errors name the field."""
    doc = {"map": {"choice": ["graph", "euclidean"]}, "num_tasks": {"integers": [3, 5]}, "num_agvs": 2,
           "k": {"uniform": [1.0, 2.0]}, "deadlines": {"choice": ["hard", "off"]}, "tightness": [4.0, 8.0]}
    (tmp_path / "gen.json").write_text(json.dumps(doc))
    cis = source_pool(str(tmp_path / "gen.json"), 0, 6)
    assert {len(ci.instance.tasks) for ci in cis} <= {3, 4, 5}
    assert all(ci.instance.constraints.deadlines in ("hard", "off") and 1 <= ci.instance.objective.k <= 2
               for ci in cis)
    folder = tmp_path / "files"
    folder.mkdir()
    for i, ci in enumerate(cis[:2]):
        from hybrid_sched.instance import instance_to_dict

        (folder / f"i{i}.json").write_text(json.dumps(instance_to_dict(ci.instance)))
    assert [ci.instance.name for ci in source_pool(str(folder), 0, 99)] == [ci.instance.name for ci in cis[:2]]
    (tmp_path / "bad.json").write_text(json.dumps({"num_task": 3}))
    with pytest.raises(InputError, match="num_task"):
        source_pool(str(tmp_path / "bad.json"), 0, 2)
    (tmp_path / "bad2.json").write_text(json.dumps({"k": {"uniform": [2.0]}}))
    with pytest.raises(InputError, match="k.uniform"):
        source_pool(str(tmp_path / "bad2.json"), 0, 2)


def test_v2_resume_reproduces_uninterrupted_run(tmp_path):
    """The v2 trainer (shared encodings per pool instance) resumes bit-identically."""
    from rl.checkpoint import load_checkpoint

    args = args_from_dict({**TINY, "total_timesteps": 192})
    train(args, tmp_path / "full", progress=False)
    train(dataclasses.replace(args, total_timesteps=96), tmp_path / "part", progress=False)
    train(args, tmp_path / "part", resume=True, progress=False)
    full, _ = load_checkpoint(tmp_path / "full" / "model")
    part, _ = load_checkpoint(tmp_path / "part" / "model")
    for k in full:
        assert torch.equal(full[k], part[k]), k


def test_cli_train_source_then_solve_model(tmp_path, capsys):
    """`hybrid-sched train --source GEN.json` writes a run folder that `solve --model DIR` uses; a solver
    without a model refuses --model with exit 2, as does a folder without a model."""
    (tmp_path / "cfg.json").write_text(json.dumps(TINY))
    (tmp_path / "gen.json").write_text(json.dumps({"map": "euclidean", "num_nodes": 12, "num_tasks": 14,
                                                   "num_agvs": {"choice": [2, 6]}}))
    run = tmp_path / "run"
    assert cli_main(["train", "--config", str(tmp_path / "cfg.json"), "--source", str(tmp_path / "gen.json"),
                     "--out", str(run), "--no-progress"]) == 0
    saved = json.loads((run / "config.json").read_text())
    assert saved["source"].endswith("gen.json")
    assert saved["max_tasks"] == 14  # the padding (12 in TINY) grown to the source
    inst = source_pool(str(tmp_path / "gen.json"), 99, 1)[0]
    from hybrid_sched.instance import instance_to_dict

    path = tmp_path / "inst.json"
    path.write_text(json.dumps(instance_to_dict(inst.instance)))
    capsys.readouterr()
    assert cli_main(["solve", str(path), "--solver", "rl", "--model", str(run), "--time-limit", "5",
                     "--output", str(tmp_path / "sol.json")]) == 0
    sol = json.loads((tmp_path / "sol.json").read_text())
    assert sol["status"] == "feasible" or sol["violations"]
    assert cli_main(["solve", str(path), "--solver", "rule", "--model", str(run)]) == 2
    assert "--model" in capsys.readouterr().err
    assert cli_main(["solve", str(path), "--solver", "rl", "--model", str(tmp_path)]) == 2
    assert cli_main(["train", "--source", str(tmp_path / "missing"), "--out", str(tmp_path / "r2")]) == 2


def test_eval_suite_summary_counts_violations_apart():
    """The suite summary: gaps over valid plans only, plans with violations counted, worse-than-rule share."""
    from rl.eval_suite import summarize

    base = {"rl_violations": 0, "greedy_violations": 0, "multi_start_violations": 0, "rule_violations": 0}
    rows = [{**base, "optimum": 100.0, "rl": 103.0, "greedy": 110.0, "multi_start": 105.0, "rule": 120.0,
             "rl_worse_than_rule": False},
            {**base, "optimum": 50.0, "rl": 50.0, "greedy": 60.0, "multi_start": 50.0, "rule": 40.0,
             "rule_violations": 1, "rl_worse_than_rule": False},
            {**base, "optimum": 10.0, "rl": 30.0, "greedy": 30.0, "multi_start": 30.0, "rule": 20.0,
             "rl_worse_than_rule": True}]
    out = summarize(rows)
    assert out["rl/mean_gap"] == pytest.approx((0.03 + 0.0 + 2.0) / 3, abs=1e-5)
    assert out["rule/with_violations"] == 1 and out["rule/mean_gap"] == pytest.approx((0.2 + 1.0) / 2, abs=1e-5)
    assert out["rl/worse_than_rule"] == 1 and out["rl/share_worse_than_rule"] == pytest.approx(1 / 3, abs=1e-4)
