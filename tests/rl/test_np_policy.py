"""The numpy actor: the torch Agent's logits and greedy actions without importing torch."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hybrid_sched.instance import load_instance
from rl import np_policy
from rl.agent_io import load_agent
from rl.checkpoint import CheckpointError, save_checkpoint
from rl.config import PolicyConfig
from rl.decode import decode
from rl.env import AGV_FEATURES, GLOBAL_FEATURES, TASK_FEATURES, DispatchVectorEnv
from rl.np_policy import NEG, NumpyAgent, load_policy
from rl.policy import Agent, obs_to_tensors
from rl.solver import DEFAULT_CHECKPOINT

ROOT = Path(__file__).resolve().parents[2]
V1_CHECKPOINT = ROOT / "rl" / "models" / "v1" / "default"
"""The previous shipped model (features v1, rl.np_policy.NumpyAgent); the shipped one is features v2."""


@pytest.fixture
def one_torch_thread():
    """Torch forwards on one thread (the machine is shared); restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _numpy_params(agent: Agent) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy() for k, v in agent.state_dict().items()}


def _random_batch(rng: np.random.Generator, B: int, M: int, N: int):
    """Random observations with random real counts, deciders and action masks."""
    m = rng.integers(1, M + 1, size=B)
    n = rng.integers(1, N + 1, size=B)
    agv_mask = (np.arange(M)[None] < m[:, None]).astype(np.int8)
    task_mask = (np.arange(N)[None] < n[:, None]).astype(np.int8)
    mask = np.zeros((B, N + 1), dtype=bool)
    mask[:, :N] = (rng.random((B, N)) < 0.6) & task_mask.astype(bool)
    mask[:, N] = rng.random(B) < 0.5
    mask[~mask.any(axis=1), N] = True
    obs = {"agv": rng.normal(size=(B, M, AGV_FEATURES)).astype(np.float32),
           "task": rng.normal(size=(B, N, TASK_FEATURES)).astype(np.float32),
           "glob": rng.normal(size=(B, GLOBAL_FEATURES)).astype(np.float32),
           "agv_mask": agv_mask, "task_mask": task_mask, "decider": rng.integers(0, m)}
    return obs, mask


@pytest.mark.parametrize("global_state", [True, False])
@pytest.mark.parametrize("shape", [(16, 2, 1, 2), (32, 4, 2, 2), (24, 3, 3, 3)])
def test_logits_equal_torch_on_random_observations(global_state, shape, one_torch_thread):
    """NumpyAgent.logits == Agent.logits (atol 1e-4) on random padded batches of several sizes."""
    d, heads, layers, ff = shape
    cfg = PolicyConfig(d_model=d, num_heads=heads, num_layers=layers, ff_mult=ff, global_state=global_state)
    torch.manual_seed(d + layers)
    agent = Agent(cfg).eval()
    np_agent = NumpyAgent(_numpy_params(agent), cfg)
    rng = np.random.default_rng(d * 10 + layers)
    for B, M, N in [(1, 1, 1), (3, 4, 9), (7, 6, 30)]:
        obs, mask = _random_batch(rng, B, M, N)
        with torch.no_grad():
            want, _ = agent.logits(obs_to_tensors(obs), torch.as_tensor(mask))
        got = np_agent.logits(obs, mask)
        assert got.shape == (B, N + 1) and got.dtype == np.float32
        assert np.array_equal(got[~mask], np.full((~mask).sum(), NEG, dtype=np.float32))
        np.testing.assert_allclose(got[mask], want.numpy()[mask], atol=1e-4, rtol=0)


def test_large_scores_take_the_stable_softmax(one_torch_thread, monkeypatch):
    """Attention weights scaled up until unshifted exp overflows: the max-subtracting branch still matches torch."""
    cfg = PolicyConfig(d_model=16, num_heads=2, num_layers=2)
    torch.manual_seed(5)
    agent = Agent(cfg).eval()
    with torch.no_grad():
        for layer in agent.encoder.layers:
            layer.self_attn.in_proj_weight[:32].mul_(12.0)  # queries and keys
    np_agent = NumpyAgent(_numpy_params(agent), cfg)
    obs, mask = _random_batch(np.random.default_rng(5), 4, 5, 12)
    with torch.no_grad():
        want, _ = agent.logits(obs_to_tensors(obs), torch.as_tensor(mask))
    got = np_agent.logits(obs, mask)
    np.testing.assert_allclose(got[mask], want.numpy()[mask], atol=1e-4, rtol=0)
    monkeypatch.setattr(np_policy, "SAFE_EXP", math.inf)  # never shift: exp overflows, so the branch was needed
    with np.errstate(over="ignore", invalid="ignore"):
        unshifted = np_agent.logits(obs, mask)
    assert not np.isfinite(unshifted[mask]).all()


def test_score_bound_holds_for_any_token():
    """Every attention score of a layer stays within the bound computed from its weights (any input)."""
    np_agent, _ = load_policy(V1_CHECKPOINT)
    assert all(lay.score_bound <= np_policy.SAFE_EXP for lay in np_agent._layers)  # the v1 model never shifts
    torch.manual_seed(3)
    big = NumpyAgent(_numpy_params(Agent(PolicyConfig(d_model=16, num_heads=2, num_layers=1))),
                     PolicyConfig(d_model=16, num_heads=2, num_layers=1))
    rng = np.random.default_rng(3)
    for agent in (np_agent, big):
        d, H, hd = agent._d, agent._h, agent._hd
        for scale in (1e-3, 1.0, 1e3):
            x = (rng.standard_t(2, size=(1, 300, d)) * scale).astype(np.float32)
            x[0, :5] = 7.0  # constant tokens: variance 0
            y = agent._normalize(x)
            for lay in agent._layers:
                q = (y @ lay.w_q + lay.b_q).reshape(300, H, hd)
                k = (np.matmul(lay.w_kt, y[0].T) + lay.b_kt).reshape(H, hd, 300)
                worst = max(float(np.abs(q[:, h] @ k[h]).max()) for h in range(H))
                assert worst <= lay.score_bound * (1 + 1e-5)


@pytest.mark.parametrize("stem", [DEFAULT_CHECKPOINT, V1_CHECKPOINT])
def test_torch_agent_still_decodes(one_torch_thread, stem):
    """decode() with the torch Agent (training and compare code): greedy equal to the numpy actor's, samples run."""
    ci = load_instance(ROOT / "instances/small/small-05-wh12x16-t12a4-return.json")
    np_agent, cfg = load_policy(stem)
    torch_agent, _ = load_agent(stem)
    got = decode(torch_agent, [ci], cfg, greedy=True, samples=3, seed=1)[0]
    ref = decode(np_agent, [ci], cfg, greedy=True, samples=0)[0]
    assert got.finished == 4 and got.greedy_objective == ref.objective
    assert got.objective <= got.greedy_objective


@pytest.mark.parametrize("path", ["instances/small/small-02-wh12x16-t8a3.json",
                                  "instances/small/small-13-wh20x20-t12a4-hardbal.json",
                                  "instances/medium/medium-wh40x60-t50a10-s210.json"])
@pytest.mark.parametrize("stem", [DEFAULT_CHECKPOINT, V1_CHECKPOINT])
def test_shipped_model_greedy_actions_equal_torch(path, one_torch_thread, stem):
    """The shipped (and the v1) model decodes greedily to the same action at every step with numpy and torch."""
    ci = load_instance(ROOT / path)
    np_agent, cfg = load_policy(stem)
    torch_agent, _ = load_agent(stem)
    cfg = dataclasses.replace(cfg, max_agvs=max(cfg.max_agvs, ci.num_agvs), max_tasks=max(cfg.max_tasks, ci.num_tasks))
    env = DispatchVectorEnv([ci], 1, config=cfg)
    obs, info = env.reset(seed=0, options={"instances": np.zeros(1, dtype=np.int64)})
    steps = 0
    while True:
        mask = info["action_mask"]
        with torch.no_grad():
            want = int(torch_agent.logits(obs_to_tensors(obs), torch.as_tensor(mask))[0].argmax(dim=-1)[0])
        assert int(np_agent.logits(obs, mask).argmax(axis=-1)[0]) == want, f"step {steps}"
        obs, _, term, _, info = env.step(np.array([want]))
        steps += 1
        if term[0]:
            break
    assert steps >= ci.num_tasks
    got = decode(np_agent, [ci], cfg, greedy=True)[0]
    assert got.routes == info["final_routes"][0]
    assert got.objective == info["final_info"]["objective"][0]


def test_sampling_is_seeded_and_valid():
    """Numpy Gumbel-max sampling: the same seed gives the same schedules, a schedule per rollout."""
    ci = load_instance(ROOT / "instances/small/small-05-wh12x16-t12a4-return.json")
    agent, cfg = load_policy(DEFAULT_CHECKPOINT)
    a = decode(agent, [ci, ci], cfg, greedy=True, samples=6, seed=4)
    b = decode(agent, [ci, ci], cfg, greedy=True, samples=6, seed=4)
    assert a == b
    assert all(r.finished == 7 and r.objective <= r.greedy_objective for r in a)
    served = sorted(j for route in a[0].routes for j in route)
    assert served == list(range(ci.num_tasks))


def test_mixed_sizes_in_one_batch_decode_like_alone():
    """Instances of different sizes in one decode call (padded, per-row key masks) give each its own greedy."""
    agent, cfg = load_policy(DEFAULT_CHECKPOINT)
    cis = [load_instance(p) for p in sorted((ROOT / "instances/small").glob("small-*.json"))[:4]]
    together = decode(agent, cis, cfg, greedy=True, samples=1, seed=0)
    for ci, res in zip(cis, together):
        alone = decode(agent, [ci], cfg, greedy=True)[0]
        assert res.greedy_objective == alone.objective and res.finished == 2


def _write(stem: Path, tensors: dict[str, np.ndarray], config: dict) -> None:
    from safetensors.numpy import save_file

    save_file(tensors, str(stem.with_suffix(".safetensors")))
    stem.with_suffix(".json").write_text(json.dumps({"format": "hybrid-sched/rl-checkpoint@1", "config": config}))


class _Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_pickle_and_wrong_shapes_are_refused(tmp_path):
    """A pickle is refused unrun; missing, unexpected or misshapen weights are refused by name."""
    marker = tmp_path / "payload-ran"
    evil = tmp_path / "evil"
    evil.with_suffix(".safetensors").write_bytes(pickle.dumps(_Payload(str(marker))))
    evil.with_suffix(".json").write_text(json.dumps({"format": "hybrid-sched/rl-checkpoint@1", "config": {}}))
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        load_policy(evil)
    assert not marker.exists()

    config = {"d_model": 16, "num_heads": 2, "num_layers": 1}
    cfg = PolicyConfig(d_model=16, num_heads=2, num_layers=1)
    torch.manual_seed(0)
    good = {f"model/{k}": v for k, v in _numpy_params(Agent(cfg)).items()}
    stem = tmp_path / "ok"
    save_checkpoint(stem, Agent(cfg), {"config": config})
    agent, _ = load_policy(stem)
    assert agent.cfg == cfg
    for name, tensors, message in [
        ("shape", {**good, "model/key.weight": np.zeros((16, 8), np.float32)}, r"key\.weight: expected shape"),
        ("missing", {k: v for k, v in good.items() if k != "model/retire"}, "missing \\['retire'\\]"),
        ("extra", {**good, "model/extra": np.zeros(3, np.float32)}, "unexpected \\['extra'\\]"),
    ]:
        _write(tmp_path / name, tensors, config)
        with pytest.raises(CheckpointError, match=message):
            load_policy(tmp_path / name)
    _write(tmp_path / "bigger", good, {**config, "d_model": 32})
    with pytest.raises(CheckpointError, match="expected shape"):
        load_policy(tmp_path / "bigger")


def test_inference_never_imports_torch():
    """load_policy + decode + the rl solver, in a fresh interpreter, leave torch unimported."""
    code = (
        "import sys\n"
        "from hybrid_sched.instance import load_instance\n"
        "from rl.np_policy import load_policy\n"
        "from rl.decode import decode\n"
        "from rl.solver import DEFAULT_CHECKPOINT\n"
        "from solvers import Budget, get_solver\n"
        "ci = load_instance('instances/small/small-01-wh12x16-t8a2.json')\n"
        "agent, cfg = load_policy(DEFAULT_CHECKPOINT)\n"
        "res = decode(agent, [ci], cfg, greedy=True, samples=2, seed=0)[0]\n"
        "assert res.routes is not None\n"
        "sol = get_solver('rl').solve(ci, Budget(time_limit_s=10.0))\n"
        "assert 'fallback' not in sol.stats, sol.stats\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0, out.stderr
