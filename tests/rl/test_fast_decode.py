"""rl.fast_decode: the same rollouts as the env loop of rl.decode (greedy, sampled, multi-start x augmentation),
its head within the guard's margin of the actor's own, and the env loop kept for what it does not implement."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rl import decode as decode_mod
from rl import fast_decode
from rl.decode import Rollouts, decode
from rl.env import EnvConfig, pack, packed
from rl.np_policy import load_policy
from rl.sampling import SamplerSpec, sample_pool
from rl.solver import DEFAULT_CHECKPOINT

V1_CHECKPOINT = DEFAULT_CHECKPOINT.parent / "v1" / "default"


@pytest.fixture(scope="module")
def shipped():
    return load_policy(DEFAULT_CHECKPOINT)


@pytest.fixture(scope="module")
def pool():
    # Every setting of the format (objective weights, balance / deadline modes, return to start, ranges, maps),
    # 3-30 tasks, 2-7 AGVs: below and above the shipped model's padding (5 AGVs, 20 tasks).
    return sample_pool(11, 12, SamplerSpec((3, 30), (2, 7), "wide"))


def _rows(plan: Rollouts, count: int):
    inst_idx = np.repeat(np.arange(count), len(plan))
    return (inst_idx, np.tile(plan.greedy, count), np.tile(plan.start, count),
            np.tile(plan.augment, count) if plan.augment.any() else None)


def _padded(cfg: EnvConfig, instances) -> EnvConfig:
    return dataclasses.replace(cfg, reward_scale=1.0, dynamic_penalty=False,
                               max_agvs=max([cfg.max_agvs] + [ci.num_agvs for ci in instances]),
                               max_tasks=max([cfg.max_tasks] + [ci.num_tasks for ci in instances]))


def test_greedy_routes_equal_the_env_loop(shipped, pool):
    """One greedy row per call (the single-row loop): routes, objective and violations of the env loop."""
    agent, cfg = shipped
    assert fast_decode.applies(agent, cfg)
    for ci in pool:
        fast = decode(agent, [ci], cfg)[0]
        ref = decode(agent, [ci], cfg, fast=False)[0]
        assert fast == ref, ci.instance.name


@pytest.mark.parametrize("which", ["three instances", "one instance"])
def test_every_row_of_a_batch_equals_the_env_loop(shipped, pool, which, monkeypatch):
    """Greedy, seeded sampled rows and forced starts on augmentations (position symmetries and AGV tie orders),
    three instances in one batch (the batch loop) or rows of one instance (the rows loop): row by row the env
    loop's plan."""
    agent, cfg = shipped
    instances = pool[:3] if which == "three instances" else [pool[5]]
    used = []
    for name in ("_Loop", "_Multi"):
        cls = getattr(fast_decode, name)
        monkeypatch.setattr(fast_decode, name, type(name, (cls,), {"run": lambda self, c=cls: used.append(c) or
                                                                   c.run(self)}))
    plan = Rollouts.plan(True, 6, starts=3, augments=10)
    inst_idx, greedy, start, augment = _rows(plan, len(instances))
    pcfg = _padded(cfg, instances)
    fast, stats = fast_decode.rollouts(agent, instances, pcfg, inst_idx, greedy, start, augment, 5, None)
    ref = decode_mod._env_rollouts(agent, instances, pcfg, inst_idx, greedy, start, augment, 5, None)
    assert stats["steps"] >= max(ci.num_tasks for ci in instances)
    assert fast == ref
    # The same through decode: the best of each instance and its greedy objective.
    assert (decode(agent, instances, cfg, samples=6, starts=3, augments=10, seed=5)
            == decode(agent, instances, cfg, samples=6, starts=3, augments=10, seed=5, fast=False))
    want = fast_decode._Loop.__mro__[1] if which == "three instances" else fast_decode._Multi.__mro__[1]
    assert used and all(c is want for c in used)


@pytest.mark.parametrize("batch", [False, True])
def test_fast_head_is_within_the_guard_margin(shipped, pool, batch):
    """At every decision the fast logits lie within half the guard's margin of the actor's own head on the
    reference features (so a decision the guard lets through is the actor's argmax)."""
    agent, cfg = shipped
    for ci in pool[3:9]:
        plan = Rollouts.plan(True, 3 if batch else 0)
        inst_idx, greedy, start, augment = _rows(plan, 1)
        _, stats = fast_decode.rollouts(agent, [ci], _padded(cfg, [ci]), inst_idx, greedy, start, augment, 2,
                                        None, verify=True)
        assert stats["steps"] >= ci.num_tasks
        assert stats["max_abs_logit_diff"] < fast_decode.MARGIN / 2, ci.instance.name


def test_near_ties_go_to_the_actors_head(shipped, pool, monkeypatch):
    """With a margin wider than any logit gap every decision goes through the actor's head: same plan."""
    agent, cfg = shipped
    ci = pool[0]
    monkeypatch.setattr(fast_decode, "MARGIN", 1e3)
    inst_idx, greedy, start, augment = _rows(Rollouts.plan(True, 0), 1)
    res, stats = fast_decode.rollouts(agent, [ci], _padded(cfg, [ci]), inst_idx, greedy, start, augment, 0, None)
    assert stats["guarded"] == stats["steps"]  # every decision, the first included
    assert res[0][0] == decode(agent, [ci], cfg, fast=False)[0].routes


def test_env_loop_for_what_the_fast_path_does_not_implement(shipped, pool, monkeypatch):
    """The v1 actor, and an EnvConfig field the fast loop does not know set away from its default, take the
    env loop; the same field at its default does not."""
    agent, cfg = shipped
    v1_agent, v1_cfg = load_policy(V1_CHECKPOINT)
    assert not fast_decode.applies(v1_agent, v1_cfg)
    assert not fast_decode.applies(agent, dataclasses.replace(cfg, features="v1"))
    assert not fast_decode.applies(agent, dataclasses.replace(cfg, feasibility_masks=True))
    Extended = dataclasses.make_dataclass("Extended", [("feasibility_mask", bool, False)], bases=(EnvConfig,),
                                          frozen=True)
    base = {fl.name: getattr(cfg, fl.name) for fl in dataclasses.fields(EnvConfig)}
    assert fast_decode.applies(agent, Extended(**base))
    off = Extended(**base, feasibility_mask=True)
    assert not fast_decode.applies(agent, off)
    called = []
    monkeypatch.setattr(fast_decode, "rollouts", lambda *a, **k: called.append(1))
    ci = pool[1]
    got = decode(agent, [ci], off)[0]  # the env loop (dataclasses.replace keeps the subclass)
    assert not called and got.routes is not None
    assert got == decode(agent, [ci], cfg, fast=False)[0]


def test_past_deadline_finishes_nothing(shipped, pool):
    agent, cfg = shipped
    assert decode(agent, pool[:2], cfg, deadline=0.0, samples=2) == decode(agent, pool[:2], cfg, deadline=0.0,
                                                                           samples=2, fast=False)
    assert decode(agent, pool[:1], cfg, deadline=0.0)[0].routes is None


def test_on_plateau_only_where_no_score_is_near_a_step():
    """Saturated ties far from tanh's last steps are exact; a score near a step or an unsaturated near-tie is not."""
    clip = np.float32(10.0)
    raw = np.array([12.0, 11.0, -3.0], dtype=np.float32)
    lt = clip * np.tanh(raw)
    assert lt[0] == lt[1]
    assert fast_decode.on_plateau(lt, raw, float(lt.max()), clip)
    near_step = np.array([12.0, 10.0 + fast_decode.SCORE_EPS / 2], dtype=np.float32)
    lt = clip * np.tanh(near_step)
    assert not fast_decode.on_plateau(lt, near_step, float(lt.max()), clip)
    close = np.array([1.0, 1.0 + 1e-6], dtype=np.float32)
    lt = clip * np.tanh(close)
    assert not fast_decode.on_plateau(lt, close, float(lt.max()), clip)


def test_repeated_decodes_share_only_what_they_never_write(shipped, pool):
    """Greedy, multi-start, sampled, then greedy again on the same instance objects (the per-instance arrays
    kept between calls): each call is the env loop's; the kept pack is pack's, read-only."""
    agent, cfg = shipped
    for ci in pool[:4]:
        ref = decode(agent, [ci], cfg, fast=False)[0]
        assert decode(agent, [ci], cfg)[0] == ref, ci.instance.name
        kw = {"starts": 3, "augments": 2, "samples": 2, "seed": 1}
        assert decode(agent, [ci], cfg, **kw) == decode(agent, [ci], cfg, fast=False, **kw)
        assert decode(agent, [ci], cfg)[0] == ref, ci.instance.name
    pcfg = _padded(cfg, pool[:1])
    kept, fresh = packed(pool[0], pcfg, rule=False), pack(pool[0], pcfg, rule=False)
    assert kept is packed(pool[0], pcfg, rule=False)
    assert kept.keys() == fresh.keys()
    for k, v in fresh.items():
        np.testing.assert_array_equal(kept[k], v)
        if isinstance(kept[k], np.ndarray):
            assert not kept[k].flags.writeable, k
