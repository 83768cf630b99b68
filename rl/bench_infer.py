"""Greedy inference time of the shipped policy: the numpy actor and the torch Agent side by side.

``python -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json --repeats 4``
prints one JSON line per instance with the wall (and process CPU) time of
each greedy rollout (policy forward passes plus environment steps, one
decision per task), through :class:`rl.np_policy.NumpyAgent` and through the
torch :class:`rl.policy.Agent` (one torch thread) in the same process, the
schedule's objective and whether both paths built the same routes; then one
line with the load times: ``load_policy`` (numpy), ``import torch`` in a fresh
interpreter, and the torch checkpoint load. ``--no-torch`` times the numpy
path alone (torch is then never imported).

``python -m rl.bench_infer --check-actions instances/small instances/medium``
decodes every instance greedily step by step with both policies and reports
the first step where their argmax actions differ (none: equal throughout) and
the largest logit difference over valid actions.

``--samples K`` times one batch of ``K`` sampled rollouts (what ``RlSolver``
runs after the greedy one) instead; the two paths draw different samples.
``--starts K --augments A`` times the multi-start batch (``min(K, n)`` first
decisions x ``A`` augmentations, one batch) instead.
``--model STEM`` (repeatable) times these checkpoints instead of the shipped one,
each in turn on every instance of the same invocation (so they share the load).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _instances(paths: list[str]):
    from hybrid_sched.instance import load_instance

    files: list[Path] = []
    for p in map(Path, paths):
        files += sorted(q for q in p.glob("*.json") if not q.name.endswith(".expected.json")) if p.is_dir() else [p]
    return [load_instance(f) for f in files]


def _time_greedy(agent, ci, cfg, repeats: int, samples: int = 0, starts: int = 0, augments: int = 1) -> dict:
    from rl.decode import decode

    wall, cpu, res = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = decode(agent, [ci], cfg, greedy=not samples, samples=samples, seed=0,
                     starts=min(starts, ci.num_tasks), augments=augments)[0]
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"sampled_s" if samples else "greedy_s": [round(t, 4) for t in wall],
            "median_s": round(statistics.median(wall), 4),
            "median_cpu_s": round(statistics.median(cpu), 4), "objective": res.objective, "routes": res.routes}


def _torch_import_s() -> float:
    code = "import time; t = time.perf_counter(); import torch; print(time.perf_counter() - t)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def _check_actions(instances, np_agent, torch_agent, env_cfg) -> dict:
    import numpy as np
    import torch

    from rl.env import DispatchVectorEnv
    from rl.policy import obs_to_tensors

    rows = []
    for ci in instances:
        cfg = dataclasses.replace(env_cfg, reward_scale=1.0, max_agvs=max(env_cfg.max_agvs, ci.num_agvs),
                                  max_tasks=max(env_cfg.max_tasks, ci.num_tasks))
        env = DispatchVectorEnv([ci], 1, config=cfg, rewards=False)
        obs, info = env.reset(seed=0, options={"instances": np.zeros(1, dtype=np.int64)})
        first_diff, max_diff, steps = None, 0.0, 0
        while True:
            mask = info["action_mask"]
            got = np_agent.logits(obs, mask)
            with torch.no_grad():
                want = torch_agent.logits(obs_to_tensors(obs), torch.as_tensor(mask))[0].numpy()
            max_diff = max(max_diff, float(np.abs(got[mask] - want[mask]).max()))
            act = int(want[0].argmax())
            if first_diff is None and int(got[0].argmax()) != act:
                first_diff = steps
            obs, _, term, _, info = env.step(np.array([act]))  # follow torch's action
            steps += 1
            if term[0]:
                break
        rows.append({"instance": ci.instance.name, "steps": steps, "first_differing_step": first_diff,
                     "max_abs_logit_diff": max_diff})
    return {"instances": len(rows), "differing": sum(r["first_differing_step"] is not None for r in rows),
            "max_abs_logit_diff": max(r["max_abs_logit_diff"] for r in rows), "per_instance": rows}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rl.bench_infer``."""
    p = argparse.ArgumentParser(prog="python -m rl.bench_infer", description=__doc__.splitlines()[0])
    p.add_argument("instances", nargs="+", help="instance files (folders with --check-actions)")
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--no-torch", action="store_true", help="time the numpy path only (never imports torch)")
    p.add_argument("--samples", type=int, default=0,
                   help="time one batch of this many sampled rollouts instead of the greedy one")
    p.add_argument("--starts", type=int, default=0, help="time the multi-start batch: first decisions per augmentation")
    p.add_argument("--augments", type=int, default=1, help="augmentations of the multi-start batch")
    p.add_argument("--model", action="append", default=None, help="checkpoint stem (repeatable; default the shipped)")
    p.add_argument("--check-actions", action="store_true",
                   help="compare the greedy actions of both policies step by step instead of timing")
    args = p.parse_args(argv)

    from rl.np_policy import load_policy
    from rl.solver import DEFAULT_CHECKPOINT

    stems = [Path(m) for m in args.model] if args.model else [DEFAULT_CHECKPOINT]
    loads: dict = {"loadavg": os.getloadavg()}
    models = []
    for stem in stems:
        t0 = time.perf_counter()
        np_agent, cfg = load_policy(stem)
        loads[f"load_policy_s {stem}"] = round(time.perf_counter() - t0, 4)
        models.append([stem, np_agent, cfg, None])
    instances = _instances(args.instances)
    if not args.no_torch or args.check_actions:
        loads["torch_import_fresh_s"] = round(_torch_import_s(), 4)
        t0 = time.perf_counter()
        import torch

        from rl.agent_io import load_agent

        torch.set_num_threads(args.threads)
        for m in models:
            m[3] = load_agent(m[0])[0]
        loads["torch_import_and_load_agent_s"] = round(time.perf_counter() - t0, 4)
    if args.check_actions:
        for stem, np_agent, cfg, torch_agent in models:
            print(json.dumps({"model": str(stem), **_check_actions(instances, np_agent, torch_agent, cfg)}))
        return 0
    for ci in instances:
        for stem, np_agent, cfg, torch_agent in models:
            row = {"model": str(stem), "instance": ci.instance.name, "num_tasks": ci.num_tasks,
                   "num_agvs": ci.num_agvs, "samples": args.samples, "starts": min(args.starts, ci.num_tasks),
                   "augments": args.augments,
                   "numpy": _time_greedy(np_agent, ci, cfg, args.repeats, args.samples, args.starts, args.augments)}
            if torch_agent is not None:
                row["torch"] = _time_greedy(torch_agent, ci, cfg, args.repeats, args.samples, args.starts,
                                            args.augments)
                row["torch"]["threads"] = args.threads
                if not args.samples:  # sampled rollouts differ (numpy vs torch generator)
                    row["same_routes"] = row["numpy"]["routes"] == row["torch"]["routes"]
                row["speedup"] = round(row["torch"]["median_s"] / row["numpy"]["median_s"], 1)
            for k in ("numpy", "torch"):
                row.get(k, {}).pop("routes", None)
            print(json.dumps(row))
    loads["loadavg_end"] = os.getloadavg()
    print(json.dumps(loads))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
