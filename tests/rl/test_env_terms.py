"""The environment's penalty terms are the evaluator's: rewards and violations from evaluate() figures.

Both environments are stepped with random valid actions on random instances
of every constraint mode; at every step the reward (objective mode, scale 1)
and the violation vector ``c`` are recomputed here from
:func:`hybrid_sched.evaluator.evaluate` on the routes so far, and the
batched twin's partial-plan terms (:func:`slot_partial_objective`) are held
equal to the same figures.
"""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_sched.batch_eval import slot_partial_objective
from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import parse_instance
from rl.env import DispatchEnv, DispatchVectorEnv, EnvConfig
from rl.sampling import SamplerSpec, sample_pool

SETTINGS = [  # every balance and deadline mode, ranges, the return leg, non-integer k, heterogeneous fleets
    dict(balance="soft", deadlines="soft", k=1.0, return_to_start=False),
    dict(balance="hard", deadlines="hard", k=1.7, return_to_start=True, max_distance=60.0),
    dict(balance="off", deadlines="off", k=2.0, return_to_start=False, max_distance=25.0),
    dict(balance="soft", deadlines="hard", k=2.5, return_to_start=True, speed=(0.5, 2.0), available_at=(0.0, 30.0)),
    dict(balance="hard", deadlines="soft", k=1.3, speed=(0.7, 1.6), max_distance=40.0, zeta=1.05, a=2.0, b=1.5),
]


@pytest.fixture(scope="module")
def pool():
    """Generated instances of every map kind and every setting above, plus the RL sampler's mix."""
    out = []
    for i, setting in enumerate(SETTINGS):
        for kind in ("warehouse", "graph", "euclidean"):
            seed = 10 * i + len(kind)
            rng = np.random.default_rng(seed)
            cfg = GeneratorConfig(map=kind, num_tasks=int(rng.integers(3, 9)), num_agvs=int(rng.integers(1, 5)),
                                  seed=seed, rows=7, cols=7, num_nodes=10, extent=40.0, one_way=0.3,
                                  tightness=(1.0, 3.0), **setting)
            out.append(compile_instance(parse_instance(generate_instance(cfg), f"<{kind}-{i}>")))
    return out + sample_pool(11, 6, SamplerSpec(task_range=(2, 9), agv_range=(1, 4), source="mix"))


def _figures(ci, routes):
    """(F without unserved term, positive balance gap or 0 with balance off, overrun per AGV, tardiness)."""
    ev = evaluate(ci, routes)
    con = ci.instance.constraints
    unserved = ci.num_tasks - sum(len(r) for r in routes)
    f = ev.objective - con.mu * (float(unserved) ** con.b if unserved else 0.0)
    m = ev.metrics
    gap = m["makespan"] - con.zeta * m["mean_agv_completion"]
    gplus = max(0.0, gap) if con.balance != "off" else 0.0
    over = [max(0.0, d - r) for d, r in zip(ev.agv_distance.tolist(), ci.max_distance.tolist())]
    return f, gplus, over, ev.tardiness


def test_the_pool_covers_the_modes(pool):
    """Soft and hard balance and deadlines, and a finite range, all occur (the test below sees every term)."""
    modes = {(ci.instance.constraints.balance, ci.instance.constraints.deadlines) for ci in pool}
    assert {"soft", "hard"} <= {b for b, _ in modes} and {"soft", "hard"} <= {d for _, d in modes}
    assert any(np.isfinite(ci.max_distance).any() for ci in pool)


def test_single_env_reward_and_violations_are_evaluator_figures(pool):
    """Reward = F(before) - F(after) and c = (balance gap growth, tardiness, overrun growth) / S, step by step."""
    env = DispatchEnv(pool, config=EnvConfig(reward_scale=1.0))
    rng = np.random.default_rng(5)
    steps = 0
    for ci in pool:
        _, info = env.reset(options={"instance": ci})
        S = float(env.st["scale"][0])
        prev = (0.0, 0.0, [0.0] * ci.num_agvs, None)  # the empty plan counts as 0 (rl/env.py, "Reward")
        done = False
        while not done:
            decider = env.decider
            act = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, reward, done, _, info = env.step(act)
            routes = [list(r) for r in env.routes]
            now = _figures(ci, routes)
            if done:
                assert reward == pytest.approx(prev[0] - evaluate(ci, routes).objective, rel=1e-12, abs=1e-9)
            else:
                assert reward == pytest.approx(prev[0] - now[0], rel=1e-12, abs=1e-9)
            tard = float(now[3][act]) if act < env.cfg.max_tasks and ci.instance.constraints.deadlines != "off" \
                else 0.0
            expected = [max(0.0, now[1] - prev[1]) / S, tard / S, max(0.0, now[2][decider] - prev[2][decider]) / S]
            np.testing.assert_allclose(info["violations"], expected, rtol=1e-12, atol=1e-12)
            prev = now
            steps += 1
    assert steps >= 50


def test_vector_env_terms_are_evaluator_figures(pool):
    """slot_partial_objective's F, balance gap, overrun and tardiness equal the evaluator's on partial plans."""
    venv = DispatchVectorEnv(pool, len(pool), config=EnvConfig())
    _, info = venv.reset(options={"instances": np.arange(len(pool))})
    rng = np.random.default_rng(6)
    checked = 0
    for _ in range(4):
        f, gplus, over, tard = slot_partial_objective(venv.st, venv.dyn)
        for i, ci in enumerate(pool):
            ef, eg, eo, et = _figures(ci, venv.routes[i][:ci.num_agvs])
            assert f[i] == pytest.approx(ef, rel=1e-9, abs=1e-7)
            assert gplus[i] == pytest.approx(eg, rel=1e-9, abs=1e-9)
            np.testing.assert_allclose(over[i, :ci.num_agvs], eo, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(tard[i, :ci.num_tasks], et, rtol=1e-9, atol=1e-9)
            checked += 1
        _, _, term, _, info = venv.step([int(rng.choice(np.flatnonzero(m))) for m in info["action_mask"]])
        if term.any():
            break
    assert checked >= 2 * len(pool)
