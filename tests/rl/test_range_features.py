"""Features ``v2r``: the decider's priced range excess in task slot 9 (``rl.features.range_price``), equal to
``v2`` elsewhere; the wide sampler's ``range_share``; a v2 checkpoint fine-tuned as v2r starts as the v2 policy."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from hybrid_sched.errors import InputError
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import compile_instance, parse_instance
from hybrid_sched.suites import sample_config
from rl.checkpoint import resolve_model
from rl.decode import decode
from rl.env import DispatchVectorEnv, EnvConfig, pack
from rl.features import RANGE_SLOT
from rl.np_policy import load_policy
from rl.solver import DEFAULT_CHECKPOINT

V2_CHECKPOINT = DEFAULT_CHECKPOINT.parent / "v2-ft"  # the previous default, a v2 model
V2 = EnvConfig(max_agvs=4, max_tasks=10, features="v2", reward_scale=1.0)
V2R = dataclasses.replace(V2, features="v2r")


def _instance(seed: int, **changes):
    cfg = GeneratorConfig(**{"map": "euclidean", "num_tasks": 8, "num_agvs": 3, "seed": seed, "num_nodes": 15,
                             "extent": 50.0, "release_horizon": 30.0, **changes})
    doc = generate_instance(cfg)
    return compile_instance(parse_instance(doc, doc["name"]), doc["name"])


def _walk(ci, cfg, steps: int):
    """Observations of the rollout that always takes the lowest pending task."""
    env = DispatchVectorEnv([ci], 1, config=cfg)
    obs, _ = env.reset(seed=0)
    out = [(obs, {k: v.copy() for k, v in env.dyn.items()})]
    for _ in range(steps):
        pending = np.flatnonzero(obs["task_d"][0, :ci.num_tasks, 0] == 0)
        obs, *_ = env.step(np.array([pending[0]]))
        out.append((obs, {k: v.copy() for k, v in env.dyn.items()}))
    return out


@pytest.mark.parametrize("rts", [False, True])
def test_range_price_by_hand(rts):
    """Slot 9 of a pending task is log1p(mu (max(0, d_after - R)^a - max(0, d_now - R)^a) / S), with the way back
    to the start in both distances under return to start; 1 for a served task."""
    ci = _instance(3, max_distance=60.0, return_to_start=rts, a=2.0, mu=10.0)
    S = float(pack(ci, V2R, rule=False)["scale"])
    dist, R = ci.dist, 60.0
    start = list(ci.agv_start)
    for obs, dyn in _walk(ci, V2R, 6):
        d = int(dyn["decider"][0])
        loc = int(dyn["loc"][0, d])
        here = start[loc] if loc < V2R.max_agvs else ci.delivery[loc - V2R.max_agvs]
        travelled = float(dyn["travelled"][0, d])
        for j in range(ci.num_tasks):
            value = obs["task_d"][0, j, RANGE_SLOT]
            if dyn["served"][0, j]:
                assert value == 1.0
                continue
            leg = dist[here, ci.pickup[j]] + ci.loaded_dist[j]
            after = travelled + leg + (dist[ci.delivery[j], start[d]] if rts else 0.0)
            now = travelled + (dist[here, start[d]] if rts else 0.0)
            inc = 10.0 * (max(0.0, after - R) ** 2 - max(0.0, now - R) ** 2)
            assert value == pytest.approx(math.log1p(inc / S), rel=1e-5, abs=1e-6)
    assert any(obs["task_d"][0, :ci.num_tasks, RANGE_SLOT].max() > 0 for obs, _ in _walk(ci, V2R, 6))


def test_v2r_is_v2_without_range_limits():
    """Without a range limit every observation of v2r equals v2's."""
    ci = _instance(4)
    for (o2, _), (o3, _) in zip(_walk(ci, V2, 7), _walk(ci, V2R, 7)):
        for k in o2:
            np.testing.assert_array_equal(o2[k], o3[k], err_msg=k)


def test_v2_checkpoint_as_v2r_with_zero_slot_decodes_the_same(tmp_path):
    """v2 weights (the previous default) read as v2r, the range slot's input weights 0, give the same plans (env
    loop against the fast decoder) on a range-limited instance: what a v2 -> v2r fine-tune starts from."""
    src = resolve_model(V2_CHECKPOINT)
    meta = json.loads(src.with_suffix(".json").read_text())
    assert meta["config"]["features"] == "v2"
    tensors = load_file(str(src.with_suffix(".safetensors")))
    tensors["model/task_dyn.0.weight"] = tensors["model/task_dyn.0.weight"].copy()
    tensors["model/task_dyn.0.weight"][:, RANGE_SLOT] = 0.0
    meta["config"]["features"] = "v2r"
    save_file(tensors, str(tmp_path / "m.safetensors"))
    (tmp_path / "m.json").write_text(json.dumps(meta))
    a2, c2 = load_policy(src)
    a3, c3 = load_policy(tmp_path / "m")
    assert c3.features == "v2r"
    ci = _instance(5, max_distance=70.0)
    d2 = decode(a2, [ci], c2, greedy=True, samples=8, seed=3, starts=3, augments=2)[0]
    d3 = decode(a3, [ci], c3, greedy=True, samples=8, seed=3, starts=3, augments=2)[0]
    assert d2.routes == d3.routes and d2.objective == d3.objective
    # with the trained slot weights the policy reads the price: the logits move
    shutil.copy(src.with_suffix(".safetensors"), tmp_path / "raw.safetensors")
    (tmp_path / "raw.json").write_text(json.dumps(meta))
    a4, _ = load_policy(tmp_path / "raw")
    obs = _walk(ci, c3, 3)[-1][0]  # after three tasks the price is not 0 for every task
    mask = np.concatenate([obs["task_d"][:, :, 0] == 0, np.ones((1, 1), bool)], axis=1)
    assert obs["task_d"][0, :ci.num_tasks, RANGE_SLOT].max() > 0
    assert not np.allclose(a3.logits(obs, mask), a4.logits(obs, mask))


def test_range_share_sets_how_often_range_limits_come():
    """``sample_config(range_share=...)``: 1 always draws a range limit, 0 never; the default is the suites' 1/4
    (their instances do not change)."""
    seen = 0
    for seed in range(40):
        base = sample_config(np.random.default_rng(seed), (8, 12), (2, 4))
        assert base == sample_config(np.random.default_rng(seed), (8, 12), (2, 4), range_share=0.25)
        assert sample_config(np.random.default_rng(seed), (8, 12), (2, 4), range_share=1.0).max_distance is not None
        assert sample_config(np.random.default_rng(seed), (8, 12), (2, 4), range_share=0.0).max_distance is None
        seen += base.max_distance is not None
    assert 0 < seen < 40


def test_range_share_is_validated():
    from rl.config import args_from_dict

    with pytest.raises(InputError, match="range_share"):
        args_from_dict({"range_share": 1.5})
    assert args_from_dict({"range_share": 0.5, "features": "v2r"}).policy_config().arch == "v2"


def test_fine_tune_v2_as_v2r_zeroes_the_slot(tmp_path):
    """init_from a v2 run into a v2r config: the range slot's input weights start at 0 (learning rate 0: the
    model written is the start), every other weight as loaded."""
    from rl.checkpoint import load_checkpoint
    from rl.train import args_from_dict, train

    tiny = {"features": "v2", "sampler": "wide", "structured_reward": False, "terminal_reward": True,
            "dynamic_penalty": False, "total_timesteps": 96, "num_envs": 4, "num_steps": 24, "num_minibatches": 2,
            "update_epochs": 1, "pool_size": 4, "eval_every": 0, "d_model": 16, "num_heads": 2, "num_layers": 1,
            "max_agvs": 4, "max_tasks": 10, "task_max": 8, "agv_max": 3, "torch_threads": 1}
    train(args_from_dict(tiny), tmp_path / "v2", progress=False)
    ft = args_from_dict({**tiny, "features": "v2r", "init_from": str(tmp_path / "v2"), "learning_rate": 0.0,
                         "range_share": 1.0})
    train(ft, tmp_path / "v2r", progress=False)
    before, _ = load_checkpoint(tmp_path / "v2" / "model")
    after, meta = load_checkpoint(tmp_path / "v2r" / "model")
    assert meta["config"]["features"] == "v2r"
    for k in before:
        if k.endswith("task_dyn.0.weight"):
            assert float(after[k][:, RANGE_SLOT].abs().max()) == 0.0
            assert float(before[k][:, RANGE_SLOT].abs().max()) > 0.0
            keep = [i for i in range(after[k].shape[1]) if i != RANGE_SLOT]
            assert np.array_equal(after[k][:, keep].numpy(), before[k][:, keep].numpy())
        elif k.startswith("model/"):
            assert np.array_equal(after[k].numpy(), before[k].numpy()), k


@pytest.fixture(scope="module")
def v2r_policy(tmp_path_factory):
    """The shipped weights read as v2r with a range-slot weight column of their own (seeded), so the slot
    moves the logits."""
    src = resolve_model(DEFAULT_CHECKPOINT)
    meta = json.loads(src.with_suffix(".json").read_text())
    assert meta["config"]["features"] in ("v2", "v2r")
    tensors = load_file(str(src.with_suffix(".safetensors")))
    w = tensors["model/task_dyn.0.weight"].copy()
    w[:, RANGE_SLOT] = np.random.default_rng(0).normal(0.0, 0.5, len(w)).astype(w.dtype)
    tensors["model/task_dyn.0.weight"] = w
    meta["config"]["features"] = "v2r"
    out = tmp_path_factory.mktemp("v2r")
    save_file(tensors, str(out / "m.safetensors"))
    (out / "m.json").write_text(json.dumps(meta))
    return load_policy(out / "m")


@pytest.fixture(scope="module")
def range_pool():
    from rl.sampling import SamplerSpec, sample_pool

    return sample_pool(12, 8, SamplerSpec((3, 30), (2, 7), "wide", range_share=1.0))


def test_fast_decode_reads_the_range_slot_as_the_env_loop(v2r_policy, range_pool):
    """rl.fast_decode with a v2r actor on range-limited instances: the single-row loop, the rows of one
    instance and a batch of instances give the env loop's plans, the head within the guard's margin."""
    from rl import decode as decode_mod
    from rl import fast_decode
    from rl.decode import Rollouts

    agent, cfg = v2r_policy
    assert fast_decode.applies(agent, cfg)
    for ci in range_pool:
        assert decode(agent, [ci], cfg)[0] == decode(agent, [ci], cfg, fast=False)[0], ci.instance.name
    for instances in (range_pool[:3], [range_pool[4]]):
        pcfg = dataclasses.replace(cfg, reward_scale=1.0, dynamic_penalty=False,
                                   max_agvs=max([cfg.max_agvs] + [ci.num_agvs for ci in instances]),
                                   max_tasks=max([cfg.max_tasks] + [ci.num_tasks for ci in instances]))
        plan = Rollouts.plan(True, 6, starts=3, augments=4)
        k = len(instances)
        args = (np.repeat(np.arange(k), len(plan)), np.tile(plan.greedy, k), np.tile(plan.start, k),
                np.tile(plan.augment, k) if plan.augment.any() else None, 5, None)
        fast, stats = fast_decode.rollouts(agent, instances, pcfg, *args, verify=True)
        assert fast == decode_mod._env_rollouts(agent, instances, pcfg, *args)
        assert stats["max_abs_logit_diff"] < fast_decode.MARGIN / 2


def test_log_terminal_reward_pays_the_log_ratio_at_the_end():
    """``reward_mode="log_terminal"``: 0 until the last step, then -log((F + c) / (F_rule + c)) in both envs."""
    from hybrid_sched.evaluator import evaluate
    from rl.env import DispatchEnv, log_ratio

    ci = _instance(7, max_distance=60.0)
    cfg = dataclasses.replace(V2R, reward_mode="log_terminal", reward_scale="rule")
    rule = float(pack(ci, cfg)["rule_obj"])
    vec = DispatchVectorEnv([ci], 1, config=cfg)
    one = DispatchEnv([ci], config=cfg)
    obs, _ = vec.reset(seed=0)
    one.reset(seed=0)
    routes = [[] for _ in range(ci.num_agvs)]
    for step in range(ci.num_tasks):
        j = int(np.flatnonzero(obs["task_d"][0, :ci.num_tasks, 0] == 0)[0])
        routes[int(obs["decider"][0])].append(j)
        obs, r_vec, *_ = vec.step(np.array([j]))
        _, r_one, done, *_ = one.step(j)
        if step < ci.num_tasks - 1:
            assert r_vec[0] == 0.0 and r_one == 0.0
    want = -float(log_ratio(evaluate(ci, tuple(tuple(x) for x in routes)).objective, rule))
    assert done and r_one == pytest.approx(want) and r_vec[0] == pytest.approx(want)
    assert want != pytest.approx(0.0)
    assert log_ratio(0.0, 5.0) == pytest.approx(math.log(0.005 / 5.005))


def test_teacher_plans_replay_in_the_mdp_and_are_kept(tmp_path, monkeypatch):
    """A solver teacher's plans: kept in teacher.jsonl (a rerun solves none again); replayed in the MDP, the
    deciders' actions rebuild every plan exactly, and the returns are the training reward's."""
    from rl import train as train_mod
    from rl.sampling import SamplerSpec, sample_pool

    args = train_mod.args_from_dict({"features": "v2r", "sampler": "wide", "structured_reward": False,
                                     "terminal_reward": True, "log_reward": True, "max_agvs": 4, "max_tasks": 10,
                                     "bc_teacher": "ls", "bc_teacher_time": 0.05, "gamma": 1.0})
    pool = sample_pool(3, 5, SamplerSpec((3, 8), (2, 3), "wide", range_share=0.5))
    plans = train_mod.teacher_plans(pool, args, tmp_path)
    assert len((tmp_path / "teacher.jsonl").read_text().splitlines()) == len(pool)

    def no_solver(name, **kw):
        raise AssertionError("a kept plan was solved again")

    monkeypatch.setattr("solvers.get_solver", no_solver)
    assert train_mod.teacher_plans(pool, args, tmp_path) == plans
    obs, masks, acts, grp, ret = train_mod.teacher_decisions(pool, plans, args)
    N = args.max_tasks
    assert masks[np.arange(len(acts)), acts].all()
    from hybrid_sched.evaluator import evaluate
    from rl.env import log_ratio, pack

    for i, ci in enumerate(pool):
        rows = np.flatnonzero(grp == i)
        routes = [[] for _ in range(ci.num_agvs)]
        for r in rows.tolist():
            if acts[r] != N:
                routes[int(obs["decider"][r])].append(int(acts[r]))
        assert tuple(tuple(x) for x in routes) == plans[i]
        want = -float(log_ratio(evaluate(ci, plans[i]).objective, float(pack(ci, args.env_config())["rule_obj"])))
        assert np.allclose(ret[rows], want)  # gamma 1: every decision's return is the final reward


def test_a_larger_pool_reuses_a_smaller_pools_teacher_plans(tmp_path, monkeypatch):
    """A pool's first instances are the smaller pool's (same seed and sampler), so a larger run reads its plans and
    solves only the new instances; plans of another teacher time are not read."""
    import dataclasses

    from rl import train as train_mod
    from rl.sampling import SamplerSpec, sample_pool

    args = train_mod.args_from_dict({"features": "v2r", "sampler": "wide", "max_agvs": 4, "max_tasks": 10,
                                     "bc_teacher": "ls", "bc_teacher_time": 0.05})
    spec = SamplerSpec((3, 8), (2, 3), "wide", range_share=0.5)
    small, large = sample_pool(5, 3, spec), sample_pool(5, 5, spec)
    assert [ci.instance.name for ci in large[:3]] == [ci.instance.name for ci in small]
    kept = train_mod.teacher_plans(small, args, tmp_path)
    assert train_mod.read_teacher_plans(tmp_path / "teacher.jsonl", large, args) == dict(enumerate(kept))
    other = dataclasses.replace(args, bc_teacher_time=0.1)
    assert train_mod.read_teacher_plans(tmp_path / "teacher.jsonl", large, other) == {}
    import solvers

    original, solved = solvers.get_solver, []

    class Counting:
        def __init__(self, name, **kw):
            self.inner = original(name, **kw)

        def solve(self, ci, budget, seed=0):
            solved.append(ci.instance.name)
            return self.inner.solve(ci, budget, seed=seed)

    monkeypatch.setattr("solvers.get_solver", Counting)
    plans = train_mod.teacher_plans(large, args, tmp_path)
    assert plans[:3] == kept and len(plans) == 5
    assert solved == [ci.instance.name for ci in large[3:]]
    assert len((tmp_path / "teacher.jsonl").read_text().splitlines()) == 5
    solved.clear()  # a worker's share of the pool, in its own file, resumed there
    part = train_mod.teacher_plans(large, args, tmp_path, indices=[1, 3], name="teacher-1.jsonl")
    assert len(part) == 2
    assert solved == [large[1].instance.name, large[3].instance.name]
    assert train_mod.teacher_plans(large, args, tmp_path, indices=[1, 3], name="teacher-1.jsonl") == part
    assert len(solved) == 2 and len((tmp_path / "teacher-1.jsonl").read_text().splitlines()) == 2


def test_a_teacher_without_a_whole_plan_is_a_clear_error(tmp_path, monkeypatch):
    """A teacher that returns no plan (or leaves tasks out) stops the run with the instance named, before the
    replay would fail on it."""
    import solvers
    from rl import train as train_mod
    from rl.sampling import SamplerSpec, sample_pool

    args = train_mod.args_from_dict({"features": "v2r", "sampler": "wide", "max_agvs": 4, "max_tasks": 10,
                                     "bc_teacher": "ls", "bc_teacher_time": 0.05})
    pool = sample_pool(7, 2, SamplerSpec((3, 8), (2, 3), "wide"))

    class NoPlan:
        def __init__(self, name, **kw):
            pass

        def solve(self, ci, budget, seed=0):
            return type("S", (), {"routes": None, "status": "unknown", "objective": None})()

    monkeypatch.setattr(solvers, "get_solver", NoPlan)
    with pytest.raises(RuntimeError, match=pool[0].instance.name + ".*bc_teacher_time"):
        train_mod.teacher_plans(pool, args, tmp_path)
