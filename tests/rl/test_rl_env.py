"""The dispatch environment: gymnasium contract, vector == single, exact objective return."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hybrid_sched.batch_eval import slot_partial_objective
from hybrid_sched.evaluator import evaluate, routes_from_ids
from hybrid_sched.instance import load_instance
from rl.env import ENV_ID, DispatchEnv, DispatchVectorEnv, EnvConfig, InvalidActionError
from rl.sampling import SamplerSpec, sample_pool

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md


def _examples():
    return sorted(p for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))


def _examples_with_optimum():
    """The spec examples whose expected file holds optimal routes (the infeasible ones have none)."""
    return [p for p in _examples()
            if json.loads(p.with_name(p.stem + ".expected.json").read_text())["optimal_routes"] is not None]


@pytest.fixture(scope="module")
def pool():
    """Seeded mix of generated instances (every map kind and mode) plus the spec examples."""
    inst = sample_pool(3, 24, SamplerSpec(task_range=(2, 12), agv_range=(1, 5), source="mix"))
    inst += sample_pool(4, 6, SamplerSpec(task_range=(3, 10), agv_range=(2, 4), source="builtin"))
    return inst + [load_instance(p) for p in _examples()]


def _random_valid(rng, mask):
    return int(rng.choice(np.flatnonzero(mask)))


def test_check_env_passes(pool):
    """gymnasium's env checker accepts the registered env (random actions remapped to valid ones)."""
    env = gym.make(ENV_ID, instances=pool[:5], invalid_action="first_valid").unwrapped
    check_env(env, skip_render_check=True)


def test_reset_option_instance_and_mask(pool):
    """reset(options={'instance': ci}) uses ci; the mask offers exactly the pending tasks and retire."""
    env = DispatchEnv(pool)
    ci = pool[0]
    obs, info = env.reset(seed=0, options={"instance": ci})
    assert env.ci is ci
    mask = info["action_mask"]
    assert mask[:ci.num_tasks].all() and not mask[ci.num_tasks:-1].any()
    assert mask[-1] == (ci.num_agvs > 1)
    assert obs["agv_mask"].sum() == ci.num_agvs and obs["task_mask"].sum() == ci.num_tasks
    assert env.observation_space.contains(obs)


def test_masked_action_is_refused(pool):
    """A served task or a forbidden retire raises InvalidActionError naming the action."""
    env = DispatchEnv(pool)
    ci = next(c for c in pool if c.num_agvs == 1 and c.num_tasks >= 2)
    env.reset(options={"instance": ci})
    with pytest.raises(InvalidActionError, match="retire"):
        env.step(env.cfg.max_tasks)
    env.step(0)
    with pytest.raises(InvalidActionError, match="task 0"):
        env.step(0)


@pytest.mark.parametrize("mode", ["objective", "terminal", "structured"])
def test_vector_env_equals_single_env(pool, mode):
    """Same observations, masks, rewards, violations and terminations, action by action, across autoresets."""
    cfg = EnvConfig(reward_mode=mode, dynamic_penalty=(mode == "structured"))
    B = 5
    venv = DispatchVectorEnv(pool, B, config=cfg)
    envs = [DispatchEnv(pool, config=cfg) for _ in range(B)]
    for e in [venv] + envs:
        e.set_multipliers([0.5, 0.2, 0.1], 2.0)
    vobs, vinfo = venv.reset(seed=7)
    state = [e.reset(options={"instance": pool[venv.slot_instance[i]]}) for i, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(120):
        for i, (obs, info) in enumerate(state):
            for k in obs:
                np.testing.assert_array_equal(np.asarray(obs[k]), vobs[k][i], err_msg=k)
            np.testing.assert_array_equal(info["action_mask"], vinfo["action_mask"][i])
        acts = np.array([_random_valid(rng, m) for m in vinfo["action_mask"]])
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(acts)
        assert not vtrunc.any()
        for i, e in enumerate(envs):
            obs, rew, term, trunc, info = e.step(acts[i])
            assert rew == pytest.approx(vrew[i], rel=1e-9, abs=1e-9)
            assert term == vterm[i] and not trunc
            np.testing.assert_allclose(info["violations"], vinfo["violations"][i], rtol=1e-9, atol=1e-12)
            if term:
                episodes += 1
                assert vinfo["final_info"]["objective"][i] == info["episode"]["objective"]
                assert vinfo["final_routes"][i] == tuple(tuple(r) for r in e.routes)
                obs, info = e.reset(options={"instance": pool[venv.slot_instance[i]]})
            state[i] = (obs, info)
    assert episodes >= 20


def test_vector_env_without_rewards_has_the_same_dynamics(pool):
    """rewards=False (decoding): same observations, masks, terminations, routes and objectives, across autoresets."""
    cfg = EnvConfig()
    full = DispatchVectorEnv(pool, 4, config=cfg)
    lean = DispatchVectorEnv(pool, 4, config=cfg, rewards=False)
    fobs, finfo = full.reset(seed=3)
    lobs, linfo = lean.reset(seed=3)
    rng = np.random.default_rng(1)
    episodes = 0
    for _ in range(100):
        for k in fobs:
            np.testing.assert_array_equal(fobs[k], lobs[k], err_msg=k)
        np.testing.assert_array_equal(finfo["action_mask"], linfo["action_mask"])
        acts = np.array([_random_valid(rng, m) for m in finfo["action_mask"]])
        fobs, _, fterm, _, finfo = full.step(acts)
        lobs, lrew, lterm, _, linfo = lean.step(acts)
        np.testing.assert_array_equal(fterm, lterm)
        assert not lrew.any() and np.isnan(linfo["violations"]).all()
        for r in np.flatnonzero(fterm):
            episodes += 1
            assert linfo["final_routes"][r] == finfo["final_routes"][r]
            assert linfo["final_info"]["objective"][r] == finfo["final_info"]["objective"][r]
            assert linfo["final_info"]["makespan"][r] == finfo["final_info"]["makespan"][r]
            assert np.isnan(linfo["final_info"]["return"][r])
    assert episodes >= 15
    with pytest.raises(ValueError, match="final_evaluate"):
        DispatchVectorEnv(pool, 2, config=cfg, rewards=False, final_evaluate=False)


@pytest.mark.parametrize("mode", ["objective", "terminal"])
def test_objective_return_is_minus_objective(pool, mode):
    """Objective and terminal modes, scale 1: the episode return equals -evaluate(final routes).objective."""
    cfg = EnvConfig(reward_mode=mode, reward_scale=1.0)
    env = DispatchEnv(pool, config=cfg)
    rng = np.random.default_rng(1)
    for ci in pool:
        _, info = env.reset(options={"instance": ci})
        total, done = 0.0, False
        while not done:
            _, r, done, _, info = env.step(_random_valid(rng, info["action_mask"]))
            total += r
        ev = evaluate(ci, env.routes)
        assert total == pytest.approx(-ev.objective, rel=1e-9, abs=1e-9)
        assert info["episode"]["objective"] == ev.objective
    venv = DispatchVectorEnv(pool, len(pool), config=cfg)
    _, info = venv.reset(options={"instances": np.arange(len(pool))})
    ret, seen = np.zeros(len(pool)), {}
    while len(seen) < len(pool):
        _, r, term, _, info = venv.step([_random_valid(rng, m) for m in info["action_mask"]])
        ret += r
        for i in np.flatnonzero(term):
            if i not in seen:
                seen[i] = (ret[i], info["final_routes"][i])
        ret[term] = 0.0
    for i, (total, routes) in seen.items():
        assert total == pytest.approx(-evaluate(pool[i], routes).objective, rel=1e-9, abs=1e-9)


def test_batched_twin_equals_evaluator(pool):
    """batch_eval.slot_partial_objective equals evaluate(...).objective minus the unserved term on partial plans."""
    cfg = EnvConfig()
    venv = DispatchVectorEnv(pool, len(pool), config=cfg)
    _, info = venv.reset(options={"instances": np.arange(len(pool))})
    rng = np.random.default_rng(2)
    for _ in range(6):
        f, *_ = slot_partial_objective(venv.st, venv.dyn)
        for i, ci in enumerate(pool):
            routes = venv.routes[i][:ci.num_agvs]
            ev = evaluate(ci, routes)
            con = ci.instance.constraints
            expected = ev.objective - con.mu * float(ev.num_unserved) ** con.b
            assert f[i] == pytest.approx(expected, rel=1e-9, abs=1e-7)
        live = [_random_valid(rng, m) for m in info["action_mask"]]
        _, _, term, _, info = venv.step(live)
        if term.any():
            break


@pytest.mark.parametrize("path", _examples_with_optimum(), ids=lambda p: p.stem)
def test_optimal_plan_is_reachable(path):
    """Replaying the proven optimum (take the next task of the route, else retire) gives its objective."""
    ci = load_instance(path)
    expected = json.loads(path.with_name(path.stem + ".expected.json").read_text())
    target = routes_from_ids(ci, expected["optimal_routes"])
    env = DispatchEnv([ci], config=EnvConfig(reward_scale=1.0))
    _, info = env.reset(options={"instance": ci})
    nxt = [0] * ci.num_agvs
    total, done = 0.0, False
    while not done:
        a = env.decider
        if nxt[a] < len(target[a]):
            action, nxt[a] = target[a][nxt[a]], nxt[a] + 1
        else:
            action = env.cfg.max_tasks
        assert info["action_mask"][action]
        _, r, done, _, info = env.step(action)
        total += r
    assert tuple(tuple(r) for r in env.routes) == target
    assert total == pytest.approx(-expected["optimal_objective"], rel=1e-9)


def test_rule_actions_reproduce_the_rule_solver(pool):
    """Following DispatchVectorEnv.rule_actions builds exactly solvers.rule's plan (the BC teacher)."""
    from solvers.rule import dispatch_shortest_first

    venv = DispatchVectorEnv(pool, len(pool), config=EnvConfig())
    venv.reset(options={"instances": np.arange(len(pool))})
    seen = {}
    while len(seen) < len(pool):
        _, _, term, _, info = venv.step(venv.rule_actions())
        for i in np.flatnonzero(term):
            seen.setdefault(int(i), info["final_routes"][i])
    for i, ci in enumerate(pool):
        assert seen[i] == dispatch_shortest_first(ci)
