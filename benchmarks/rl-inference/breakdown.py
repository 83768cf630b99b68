"""Where one greedy decode's time goes (fast path): the environment's construction (``rl.env.pack`` and,
inside it, the dict of every map node's coordinates), the encoder, and the decision loop.

    python benchmarks/rl-inference/breakdown.py INSTANCE.json [--repeats 7]

One JSON line per instance: medians over the repeats of process CPU seconds per part. The rollout runs with one
BLAS thread, as ``rl.fast_decode.rollouts`` runs it (OpenBLAS threads cost more than they give at these sizes).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time

import numpy as np

from hybrid_sched._platform import one_blas_thread
from hybrid_sched.instance import load_instance
from rl import fast_decode
from rl.env import DispatchVectorEnv, pack
from rl.np_policy import load_policy
from rl.solver import DEFAULT_CHECKPOINT


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("instances", nargs="+")
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args()
    agent, cfg = load_policy(DEFAULT_CHECKPOINT)
    for path in args.instances:
        ci = load_instance(path)
        c = dataclasses.replace(cfg, reward_scale=1.0, dynamic_penalty=False,
                                max_agvs=max(cfg.max_agvs, ci.num_agvs), max_tasks=max(cfg.max_tasks, ci.num_tasks))
        parts: dict[str, list[float]] = {k: [] for k in ("node_xy_dict", "pack", "env_init_and_reset",
                                                         "rollout_after_env", "rollout_total")}
        one, start, idx = np.ones(1, dtype=bool), -np.ones(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        for _ in range(args.repeats):
            t0 = time.process_time()
            {nd.id: (nd.x, nd.y) for nd in ci.instance.map.nodes}  # what rl.env.pack builds first
            t1 = time.process_time()
            pack(ci, c, rule=False)
            t2 = time.process_time()
            DispatchVectorEnv([ci], 1, config=c, rewards=False).reset(seed=0, options={"instances": idx})
            t3 = time.process_time()
            loop = fast_decode._Single(agent, [ci], c, idx, one, start, None, 0, None, False)
            t4 = time.process_time()
            with one_blas_thread():
                loop.run()
            t5 = time.process_time()
            parts["node_xy_dict"].append(t1 - t0)
            parts["pack"].append(t2 - t1)
            parts["env_init_and_reset"].append(t3 - t2)
            parts["rollout_after_env"].append(t5 - t4)
            parts["rollout_total"].append(t5 - t3)
        print(json.dumps({"instance": ci.instance.name, "num_tasks": ci.num_tasks, "num_agvs": ci.num_agvs,
                          "map_nodes": len(ci.instance.map.nodes), "key_nodes": len(ci.key_nodes),
                          "loadavg": os.getloadavg(), "repeats": args.repeats,
                          **{k + "_cpu_s": round(statistics.median(v), 4) for k, v in parts.items()}}))


if __name__ == "__main__":
    main()
