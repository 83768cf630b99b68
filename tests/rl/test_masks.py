"""Feasibility masks of the dispatch MDP (``EnvConfig.feasibility_masks``): exact for hard deadlines, never empty."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import GeneratorConfig, generate_instance
from hybrid_sched.instance import compile_instance, load_instance, parse_instance
from rl.env import DispatchEnv, DispatchVectorEnv, EnvConfig

INFEASIBLE = Path(__file__).resolve().parents[1] / "data" / "spec_examples" / "ex-013-hard-deadlines.json"  # origin:
# tests/data/README.md
MASKED = EnvConfig(max_agvs=5, max_tasks=12, reward_scale=1.0, feasibility_masks=True)
PLAIN = dataclasses.replace(MASKED, feasibility_masks=False)


def _instance(seed: int, **changes):
    cfg = GeneratorConfig(**{"map": "euclidean", "num_tasks": 8, "num_agvs": 3, "seed": seed, "num_nodes": 15,
                             "extent": 50.0, "release_horizon": 30.0, **changes})
    doc = generate_instance(cfg)
    return compile_instance(parse_instance(doc, doc["name"]), doc["name"])


@pytest.fixture(scope="module")
def hard_pool():
    """Hard deadlines of several tightnesses (some tight enough that the masks cut actions), and the spec
    example no plan of which meets its deadlines (the masks fall back there)."""
    return [_instance(s, deadlines="hard", tightness=t) for s, t in
            zip(range(12), [(2.0, 4.0), (3.0, 6.0), (4.0, 8.0)] * 4)] + [load_instance(INFEASIBLE)]


@pytest.fixture(scope="module")
def range_pool():
    return [_instance(100 + s, max_distance=m, return_to_start=s % 2 == 1, deadlines="soft")
            for s, m in zip(range(8), [80.0, 120.0, 160.0, 250.0] * 2)]


def _random_plans(pool, cfg, rollouts, seed):
    """Random valid rollouts of every instance: (instance index, actions, routes) per finished episode."""
    env = DispatchVectorEnv(pool, len(pool) * rollouts, config=cfg)
    _, info = env.reset(seed=seed, options={"instances": np.repeat(np.arange(len(pool)), rollouts)})
    rng = np.random.default_rng(seed)
    slots = np.repeat(np.arange(len(pool)), rollouts)
    acts: list[list[int]] = [[] for _ in slots]
    out, live = [], np.ones(len(slots), dtype=bool)
    while live.any():
        mask = info["action_mask"]
        assert mask.any(axis=1).all()  # never an empty mask
        a = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        for r in np.flatnonzero(live):
            acts[r].append(int(a[r]))
        _, _, term, _, info = env.step(a)
        for r in np.flatnonzero(term & live):
            out.append((int(slots[r]), acts[r], info["final_routes"][r]))
            live[r] = False
    return out


def _replay(ci, actions, cfg):
    """Step the single env through ``actions``; the masks it reports before each, and its routes."""
    env = DispatchEnv([ci], config=cfg)
    _, info = env.reset(options={"instance": ci})
    masks = []
    for a in actions:
        masks.append(info["action_mask"].copy())
        if not info["action_mask"][a]:
            return masks, None
        _, _, _, _, info = env.step(a)
    return masks, tuple(tuple(r) for r in env.routes)


def _all_plans(n: int, m: int):
    """Every plan of n tasks on m AGVs: each ordered split of each permutation."""
    seen = set()
    for perm in itertools.permutations(range(n)):
        for labels in itertools.product(range(m), repeat=n):
            plan = tuple(tuple(t for t, g in zip(perm, labels) if g == a) for a in range(m))
            if plan not in seen:
                seen.add(plan)
                yield plan


def _follow(ci, plan, cfg):
    """Build ``plan`` in the single env (the decider takes its next task, else retires); the actions the
    masks cut on the way (offered without the masks, not with them), or None when the plan is masked out."""
    env = DispatchEnv([ci], config=cfg)
    _, info = env.reset(options={"instance": ci})
    plain = DispatchEnv([ci], config=dataclasses.replace(cfg, feasibility_masks=False))
    _, p_info = plain.reset(options={"instance": ci})
    nxt, done, cut = [0] * ci.num_agvs, False, 0
    while not done:
        a = env.decider
        action = plan[a][nxt[a]] if nxt[a] < len(plan[a]) else cfg.max_tasks
        nxt[a] += nxt[a] < len(plan[a])
        cut += int((p_info["action_mask"] & ~info["action_mask"]).sum())
        if not info["action_mask"][action]:
            return None
        _, _, done, _, info = env.step(action)
        _, _, _, _, p_info = plain.step(action)
    assert tuple(tuple(r) for r in env.routes) == plan
    return cut


@pytest.mark.parametrize("seed,m", [(0, 2), (1, 3), (4, 2), (5, 3)])
def test_masks_keep_every_feasible_plan(seed, m):
    """Brute force on 5 tasks with tight hard deadlines: every plan that meets them is allowed step by
    step by the masks (they are exact for hard deadlines), and on the way the masks cut actions."""
    ci = _instance(200 + seed, num_tasks=5, num_agvs=m, deadlines="hard", tightness=(3.0, 6.0),
                   release_horizon=15.0)
    feasible = [plan for plan in _all_plans(5, m) if not evaluate(ci, plan).violations]
    if not feasible:  # no plan meets the deadlines: the masks must still let some plan through
        assert _random_plans([ci], MASKED, rollouts=4, seed=seed)
        return
    cuts = [_follow(ci, plan, MASKED) for plan in feasible]
    assert None not in cuts
    assert sum(cuts) > 0


def test_masked_rollouts_break_fewer_deadlines(hard_pool):
    """Random rollouts under the masks break fewer hard deadlines than without them."""
    def broken(cfg):
        return sum(len(evaluate(hard_pool[i], routes).violations)
                   for i, _, routes in _random_plans(hard_pool, cfg, rollouts=16, seed=2))

    assert broken(MASKED) < broken(PLAIN)


def test_range_mask_takes_out_the_tasks_past_the_range(range_pool):
    """With a range limit the decider is offered only the tasks it can take within its range
    (the way back included with return to start), unless none is left; vector and single env agree."""
    venv = DispatchVectorEnv(range_pool, len(range_pool), config=MASKED)
    _, info = venv.reset(seed=0, options={"instances": np.arange(len(range_pool))})
    rng = np.random.default_rng(0)
    cut, fallback, checked = 0, 0, 0
    singles = [DispatchEnv([ci], config=MASKED) for ci in range_pool]
    s_info = [e.reset(options={"instance": ci})[1] for e, ci in zip(singles, range_pool)]
    live = np.ones(len(range_pool), dtype=bool)
    while live.any():
        d = venv.dyn
        for r in np.flatnonzero(live):
            ci = range_pool[r]
            a = int(d["decider"][r])
            pos = ci.agv_start[a] if not venv.routes[r][a] else ci.delivery[venv.routes[r][a][-1]]
            pending = [j for j in range(ci.num_tasks) if not d["served"][r, j]]
            back = [ci.dist[ci.delivery[j], ci.agv_start[a]] if ci.instance.constraints.return_to_start else 0.0
                    for j in range(ci.num_tasks)]
            within = [j for j in pending if d["travelled"][r, a] + (ci.dist[pos, ci.pickup[j]] + ci.loaded_dist[j])
                      + back[j] <= ci.max_distance[a]]
            offered = np.flatnonzero(info["action_mask"][r, :ci.num_tasks]).tolist()
            assert offered == (within if within else pending)
            assert (info["action_mask"][r] == s_info[r]["action_mask"]).all()
            cut += len(pending) - len(offered)
            fallback += not within
            checked += 1
        a = np.array([rng.choice(np.flatnonzero(m)) for m in info["action_mask"]])
        for r in np.flatnonzero(live):
            _, _, _, _, s_info[r] = singles[r].step(int(a[r]))
        _, _, term, _, info = venv.step(a)
        live &= ~term
    assert checked > 40 and cut > 0 and fallback > 0



def test_fine_tuning_starts_from_the_given_weights(tmp_path):
    """``init_from`` loads another run's weights into a fresh run (masks on, wide instances); with a zero step
    size they come out unchanged, and a checkpoint of another shape is refused naming the key."""
    import torch

    from hybrid_sched.errors import InputError
    from rl.checkpoint import load_checkpoint
    from rl.train import args_from_dict, train

    tiny = {"total_timesteps": 96, "num_envs": 4, "num_steps": 24, "num_minibatches": 2, "update_epochs": 1,
            "pool_size": 8, "eval_every": 0, "d_model": 16, "num_heads": 2, "num_layers": 1, "max_agvs": 5,
            "max_tasks": 12, "task_min": 5, "task_max": 8, "agv_max": 3, "sampler": "wide", "torch_threads": 1,
            "feasibility_masks": True}
    base = train(args_from_dict({**tiny, "seed": 3}), tmp_path / "base", progress=False)
    tuned = train(args_from_dict({**tiny, "seed": 4, "learning_rate": 0.0, "init_from": str(tmp_path / "base")}),
                  tmp_path / "tuned", progress=False)
    a, _ = load_checkpoint(base)
    b, meta = load_checkpoint(tuned)
    model = [k for k in a if k.startswith("model/")]
    assert model and all(torch.equal(a[k], b[k]) for k in model)
    assert meta["config"]["feasibility_masks"] is True
    with pytest.raises(InputError, match="init_from"):
        train(args_from_dict({**tiny, "d_model": 8, "init_from": str(tmp_path / "base")}), tmp_path / "bad",
              progress=False)


def test_masks_off_gives_the_default_mdp():
    """With the masks off the range switch does not reach the env config (the default MDP, which the fast decoder
    of rl.fast_decode implements); with them on it does."""
    from rl.config import Args

    assert Args(feasibility_masks=False, range_mask=False).env_config() == Args().env_config()
    cfg = Args(feasibility_masks=True, range_mask=False).env_config()
    assert cfg.feasibility_masks and not cfg.range_mask
