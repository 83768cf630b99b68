"""Environment throughput: the batched vector env against SyncVectorEnv of single envs.

``python -m rl.bench_env [--num-envs 256] [--steps 200] [--pool 200] [--seed 0]``
draws a seeded pool of instances, steps both vectorisations with uniformly
random valid actions (same machine, same process) and prints decisions per
second of each and their ratio, as one JSON line on stdout. The batched env
is measured twice: scoring every finished schedule with ``evaluate`` (as in
training) and with its batched twin only (``final_evaluate=False``).
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

from rl.env import DispatchEnv, DispatchVectorEnv, EnvConfig
from rl.sampling import sample_pool


def _random_actions(rng: np.random.Generator, masks: np.ndarray) -> np.ndarray:
    """One uniformly random valid action per row of ``masks``."""
    u = rng.random(masks.shape) * masks
    return np.argmax(u, axis=1)


def run(env, steps: int, seed: int) -> float:
    """Decisions per second over ``steps`` vector steps of random valid actions."""
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, _, _, info = env.step(_random_actions(rng, info["action_mask"]))
    return steps * env.num_envs / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rl.bench_env", description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=200, help="vector steps per measurement")
    p.add_argument("--pool", type=int, default=200, help="instances in the seeded pool")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    pool = sample_pool(args.seed, args.pool)
    cfg = EnvConfig()
    batched = DispatchVectorEnv(pool, args.num_envs, config=cfg)
    sync = gym.vector.SyncVectorEnv([lambda: DispatchEnv(pool, config=cfg) for _ in range(args.num_envs)],
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    batched_fast = DispatchVectorEnv(pool, args.num_envs, config=cfg, final_evaluate=False)
    for env in (batched, batched_fast, sync):
        run(env, 5, args.seed)  # warm-up: pack caches
    b = run(batched, args.steps, args.seed)
    bf = run(batched_fast, args.steps, args.seed)
    s = run(sync, max(1, args.steps // 4), args.seed)
    print(json.dumps({"num_envs": args.num_envs, "pool": args.pool, "steps": args.steps,
                      "batched_decisions_per_s": round(b), "batched_no_final_evaluate_decisions_per_s": round(bf),
                      "sync_decisions_per_s": round(s), "speedup": round(b / s, 1),
                      "speedup_no_final_evaluate": round(bf / s, 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
