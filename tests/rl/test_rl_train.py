"""The IPPO trainer: a smoke run, exact resume, divergence stop, safe checkpoint loading, config errors."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import pickle

import pytest
import torch

from hybrid_sched.errors import InputError
from rl.agent_io import load_agent
from rl.checkpoint import CheckpointError, load_checkpoint
from rl.train import Args, TrainingDivergedError, args_from_dict, train

TINY = {"total_timesteps": 192, "num_envs": 4, "num_steps": 24, "num_minibatches": 2, "update_epochs": 2,
        "pool_size": 8, "eval_every": 0, "d_model": 16, "num_heads": 2, "num_layers": 1, "max_agvs": 5,
        "max_tasks": 12, "task_max": 8, "agv_max": 3, "sampler": "builtin", "torch_threads": 1}


def tiny(**changes) -> Args:
    return dataclasses.replace(args_from_dict(TINY), **changes)


def test_two_update_smoke_run(tmp_path):
    """Two updates write the log, a checkpoint, the final model and the curves; every logged loss is finite."""
    args = tiny(total_timesteps=192, eval_every=1, val_size=3, val_dir=str(tmp_path / "none"))
    stem = train(args, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "log.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["update"]) for r in rows] == [1, 2]
    for r in rows:
        for key in ("losses/pg", "losses/value", "losses/entropy", "losses/approx_kl", "mu",
                    "lambda/balance", "val/ratio_to_rule"):
            assert r[key] not in ("", "nan") and abs(float(r[key])) < 1e9, key
    assert float(rows[1]["mu"]) == pytest.approx(1.05**2)
    assert (tmp_path / "run" / "curves.png").stat().st_size > 0
    agent, loaded = load_agent(stem)
    assert loaded.d_model == 16
    assert sum(p.numel() for p in agent.parameters()) > 0


def test_resume_reproduces_uninterrupted_run(tmp_path):
    """Stopping after one update and resuming gives bit-identical weights and multipliers."""
    args = tiny()
    train(args, tmp_path / "full", progress=False)
    train(dataclasses.replace(args, total_timesteps=96), tmp_path / "part", progress=False)
    train(args, tmp_path / "part", resume=True, progress=False)
    full, meta_full = load_checkpoint(tmp_path / "full" / "model")
    part, meta_part = load_checkpoint(tmp_path / "part" / "model")
    assert full.keys() == part.keys()
    for k in full:
        assert torch.equal(full[k], part[k]), k
    assert meta_full["multipliers"] == meta_part["multipliers"]
    with open(tmp_path / "part" / "log.csv", newline="") as fh:
        assert [int(r["update"]) for r in csv.DictReader(fh)] == [1, 2]


def test_fresh_run_refuses_existing_run(tmp_path):
    """Training into a folder that holds a run needs --resume."""
    train(tiny(total_timesteps=96), tmp_path / "run", progress=False)
    with pytest.raises(InputError, match="--resume"):
        train(tiny(total_timesteps=96), tmp_path / "run", progress=False)


def test_divergence_stops_and_keeps_last_good_checkpoint(tmp_path):
    """An exploding loss stops the run with a clear message; the last checkpoint stays at the good update."""
    train(tiny(total_timesteps=96), tmp_path / "run", progress=False)
    with pytest.raises(TrainingDivergedError, match="diverged at update 2.*last good checkpoint"):
        train(tiny(total_timesteps=192, loss_limit=1e-12), tmp_path / "run", resume=True, progress=False)
    _, meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last")
    assert meta["update"] == 1


class _Payload:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.mark.parametrize("kind", ["raw-pickle", "torch-save"])
def test_pickle_checkpoint_is_refused_without_running(tmp_path, kind):
    """A pickle payload in place of the safetensors file is refused and never executed."""
    marker = tmp_path / "payload-ran"
    stem = tmp_path / "evil"
    if kind == "raw-pickle":
        stem.with_suffix(".safetensors").write_bytes(pickle.dumps(_Payload(str(marker))))
    else:
        torch.save({"w": _Payload(str(marker))}, stem.with_suffix(".safetensors"))
    stem.with_suffix(".json").write_text(json.dumps({"format": "hybrid-sched/rl-checkpoint@1", "config": {}}))
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        load_checkpoint(stem)
    with pytest.raises(CheckpointError):
        load_agent(stem)
    assert not marker.exists()


@pytest.mark.parametrize("doc, message", [
    ({"learning_rat": 0.1}, "unknown key 'learning_rat'"),
    ({"num_envs": "8"}, "num_envs: expected int"),
    ({"global_state": 1}, "global_state: expected bool"),
    ({"sampler": "nope"}, "sampler: expected one of"),
    ({"num_envs": 3, "num_steps": 3, "num_minibatches": 2}, "divisible"),
])
def test_bad_config_names_the_key(doc, message):
    """Config errors are InputErrors naming the offending key."""
    with pytest.raises(InputError, match=message):
        args_from_dict(doc, "cfg.json")


@pytest.mark.parametrize("global_state", [True, False])
def test_grouped_forward_equals_full_padding(global_state):
    """evaluate_grouped (padding cut per task-count group) gives the full-padding log-probs, entropy, value, grads."""
    import numpy as np

    from rl.env import DispatchVectorEnv
    from rl.policy import Agent, obs_to_tensors
    from rl.sampling import SamplerSpec, sample_pool
    from rl.train import evaluate_grouped

    args = tiny(global_state=global_state)
    pool = sample_pool(3, 12, SamplerSpec((2, 8), (2, 3), "builtin"))
    envs = DispatchVectorEnv(pool, 12, config=args.env_config())
    obs, info = envs.reset(seed=5)
    rng = np.random.default_rng(0)
    rows, masks, acts = [], [], []
    for _ in range(6):
        mask = info["action_mask"]
        act = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        rows.append({k: v.copy() for k, v in obs.items()})
        masks.append(mask.copy())
        acts.append(act)
        obs, _, _, _, info = envs.step(act)
    b = obs_to_tensors({k: np.concatenate([r[k] for r in rows]) for k in rows[0]})
    mask, act = torch.as_tensor(np.concatenate(masks)), torch.as_tensor(np.concatenate(acts))
    sizes = b["task_mask"].sum(1)
    assert len(torch.unique(sizes)) >= 3 and int(sizes.max()) < args.max_tasks  # several groups, all trimmed
    assert bool((act == args.max_tasks).any())  # retire is among the actions
    torch.manual_seed(0)
    agent = Agent(args.policy_config())

    def grads(lp, ent, val):
        agent.zero_grad()
        (-(lp * torch.linspace(0, 1, len(lp))).mean() + (val[:, 0] ** 2).mean() - ent.mean()).backward()
        return torch.cat([p.grad.flatten() for p in agent.parameters() if p.grad is not None])

    _, lp, ent, val = agent.get_action_and_value(b, act, mask=mask)
    logits, _ = agent.logits(b, mask)
    g_full = grads(lp, ent, val)
    lp2, ent2, val2, hit = evaluate_grouped(agent, b, act, mask, bucket=2)
    g_grouped = grads(lp2, ent2, val2)
    torch.testing.assert_close(lp2, lp, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ent2, ent, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(val2, val, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(g_grouped, g_full, atol=1e-5, rtol=1e-4)
    assert torch.equal(hit, logits.argmax(-1) == act)


def test_compare_suite_reports_paper_figures(tmp_path):
    """rl.compare: objectives and the paper's three figures of rule and greedy agree with the evaluator."""
    import shutil
    from pathlib import Path

    import numpy as np

    from hybrid_sched.evaluator import evaluate
    from hybrid_sched.instance import load_instance
    from rl.compare import PAPER_FIGURES, compare_suite
    from rl.decode import decode
    from rl.policy import Agent
    from solvers.rule import dispatch_shortest_first

    src = sorted(Path("instances/tiny").glob("*.json"))[:3]
    for p in src:
        shutil.copy(p, tmp_path / p.name)
    args = tiny()
    torch.manual_seed(0)
    agent = Agent(args.policy_config())
    agent.eval()
    out = compare_suite(agent, args, tmp_path, samples=2, seed=0)
    cis = [load_instance(p) for p in sorted(tmp_path.glob("*.json"))]
    rule = [evaluate(ci, dispatch_shortest_first(ci)) for ci in cis]
    greedy = [evaluate(ci, d.routes) for ci, d in zip(cis, decode(agent, cis, args.env_config(), greedy=True))]
    assert out["instances"] == 3 and out["best_of_2_mean"] <= out["greedy_mean"] + 1e-9
    assert out["greedy_mean"] == pytest.approx(np.mean([ev.objective for ev in greedy]))
    for key in PAPER_FIGURES:
        assert out[f"rule_{key}"] == pytest.approx(np.mean([ev.metrics[key] for ev in rule]))
        assert out[f"greedy_{key}"] == pytest.approx(np.mean([ev.metrics[key] for ev in greedy]))


def test_ablation_table_reads_the_arm_files(tmp_path):
    """rl.compare --ablation-table: one row per arm with its flags, last validation and comparison figures."""
    from rl.compare import main

    suite = {"suite": "instances/small", "instances": 2, "greedy_vs_rule": -0.25, "best_of_4_vs_rule": -0.5,
             "optima_known": 2, "rule_gap_to_optimum": 1.0, "greedy_gap_to_optimum": 0.5,
             "best_of_4_gap_to_optimum": 0.125, "rule_mean_completion": 7.0, "greedy_mean_completion": 6.0,
             "rule_penalty": 3.0, "greedy_penalty": 2.0, "rule_mean_tardiness": 1.0, "greedy_mean_tardiness": 0.5}
    (tmp_path / "armA-compare.json").write_text(json.dumps({"samples": 4, "suites": [suite]}))
    (tmp_path / "armA-config.json").write_text(json.dumps(
        {"structured_reward": True, "dynamic_penalty": False, "kl_correction": True, "global_state": False}))
    (tmp_path / "armA-log.csv").write_text(
        "update,global_step,val/ratio_to_rule,episode/mean_completion,episode/penalty,episode/mean_tardiness\n"
        "1,10,0.9,1,2,3\n2,20,,4,5,6\n")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["--ablation-table", str(tmp_path), "--arms", "armA"]) == 0
    row = next(ln for ln in buf.getvalue().splitlines() if ln.startswith("| `armA`"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells == ["`armA`", "on", "**off**", "on", "**off**", "20", "0.900", "-25.0%", "-50.0%",
                     "+50.0% / +12.5%", "6 / 2 / 0.5", "4 / 5 / 6"]
