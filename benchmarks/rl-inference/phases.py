"""Where the single-row greedy decode's time goes now (rl.fast_decode._Single), next to the whole call.

    python benchmarks/rl-inference/phases.py INSTANCE.json [--repeats 9]

One JSON line: medians over the repeats of process CPU milliseconds: ``whole`` (``decode(agent, [ci], cfg)``),
then the parts of one rollout run by hand with one BLAS thread, as ``rl.fast_decode.rollouts`` runs it: ``init``
(the kept reset state and folded head), ``encode`` (the actor's per-row cache of the encoding), ``setup`` (the
per-slot arrays), ``scores`` (the fast head, every decision), ``step`` (every action applied), ``loop`` (the
decision loop in all, with its argmax and guard checks). The instance is decoded once before (warm).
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
from rl import fast_decode as fd
from rl.decode import decode
from rl.np_policy import load_policy
from rl.solver import DEFAULT_CHECKPOINT


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("instance")
    p.add_argument("--repeats", type=int, default=9)
    args = p.parse_args()
    agent, cfg = load_policy(DEFAULT_CHECKPOINT)
    ci = load_instance(args.instance)
    c = dataclasses.replace(cfg, reward_scale=1.0, dynamic_penalty=False, max_agvs=max(cfg.max_agvs, ci.num_agvs),
                            max_tasks=max(cfg.max_tasks, ci.num_tasks))
    one, start, idx = np.ones(1, dtype=bool), -np.ones(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    decode(agent, [ci], cfg)
    parts: dict[str, list[float]] = {k: [] for k in ("whole", "init", "encode", "setup", "loop", "scores", "step")}
    pc = time.process_time
    for _ in range(args.repeats):
        t0 = pc()
        decode(agent, [ci], cfg)
        parts["whole"].append(pc() - t0)
        with one_blas_thread():
            t0 = pc()
            run = fd._Single(agent, [ci], c, idx, one, start, None, 0, None, False)
            t1 = pc()
            run.h = agent.encoded(run.obs0)
            t2 = pc()
            run._setup(run.h)
            run.clipf = float(run.W.clip)
            t3 = pc()
            scores = step = 0.0
            act = run._decide()
            while True:
                a = pc()
                done = run._step1(act)
                step += pc() - a
                if done:
                    break
                a = pc()
                act = run._decide()
                scores += pc() - a
            t4 = pc()
        for k, v in zip(("init", "encode", "setup", "loop", "scores", "step"), (t1 - t0, t2 - t1, t3 - t2, t4 - t3,
                                                                               scores, step)):
            parts[k].append(v)
    print(json.dumps({"instance": ci.instance.name, "num_tasks": ci.num_tasks, "num_agvs": ci.num_agvs,
                      "repeats": args.repeats, "loadavg": os.getloadavg(),
                      **{k + "_cpu_ms": round(statistics.median(v) * 1e3, 2) for k, v in parts.items()}}))


if __name__ == "__main__":
    main()
