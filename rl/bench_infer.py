"""Greedy inference time of the shipped policy on one instance.

``python -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json --repeats 4``
prints the wall time of each greedy rollout (policy forward passes plus
environment steps, one decision per task) and the schedule's objective.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rl.bench_infer``."""
    p = argparse.ArgumentParser(prog="python -m rl.bench_infer", description=__doc__.splitlines()[0])
    p.add_argument("instance")
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = p.parse_args(argv)

    import torch

    from hybrid_sched.instance import load_instance
    from rl.decode import decode
    from rl.solver import DEFAULT_CHECKPOINT
    from rl.train import load_agent

    torch.set_num_threads(args.threads)
    agent, train_args = load_agent(DEFAULT_CHECKPOINT)
    cfg = train_args.env_config()
    ci = load_instance(args.instance)
    times, objective = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        objective = decode(agent, [ci], cfg, greedy=True, samples=0, seed=0)[0].objective
        times.append(time.perf_counter() - t0)
    print(json.dumps({"instance": ci.instance.name, "num_tasks": ci.num_tasks, "num_agvs": ci.num_agvs,
                      "greedy_s": [round(t, 4) for t in times], "median_s": round(statistics.median(times), 4),
                      "objective": objective, "threads": args.threads}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
