"""Greedy inference time of the shipped policy: the numpy actor and the torch Agent side by side.

``python -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json --repeats 4``
prints one JSON line per instance with the wall (and process CPU) time of
each greedy rollout (after one untimed one) (policy forward passes plus environment steps, one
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

The numpy row (``numpy``) is :func:`rl.decode.decode` as the solvers call it: the loop of
:mod:`rl.fast_decode` where it applies. ``--env-loop`` also times the environment loop
(``decode(..., fast=False)``, the reference) in the same invocation, each repeat of the two
paths in turn (row ``numpy_env``, and ``same_routes_env``: both built the same plan).
``--check-fast`` decodes every instance greedily with both and reports whether the routes are
equal, the decisions the fast loop's guard sent to the actor's head, and (its ``verify`` mode)
the largest difference of the fast logits from the actor's over valid actions and the decisions
whose fast choice before the guard differs from the actor's. With ``--check-rows K`` it also
decodes one batch per instance (the greedy row, ``K`` seeded sampled rows, ``K`` forced starts on
each of 9 augmentations: the rows loop of one instance) both ways and counts the rows whose plans
differ.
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


def _time_greedy(agent, ci, cfg, repeats: int, samples: int = 0, starts: int = 0, augments: int = 1,
                 paths: tuple[bool, ...] = (True,)) -> list[dict]:
    """Timings of ``decode`` per path (``fast`` True / False), the paths' repeats in turn, after one untimed
    decode (the compiled instance computes its distance rows on first use)."""
    from rl.decode import decode

    decode(agent, [ci], cfg, greedy=not samples, samples=samples, seed=0, starts=min(starts, ci.num_tasks),
           augments=augments, fast=paths[0])
    wall = {p: [] for p in paths}
    cpu = {p: [] for p in paths}
    res = {}
    for _ in range(repeats):
        for p in paths:
            t0, c0 = time.perf_counter(), time.process_time()
            res[p] = decode(agent, [ci], cfg, greedy=not samples, samples=samples, seed=0,
                            starts=min(starts, ci.num_tasks), augments=augments, fast=p)[0]
            wall[p].append(time.perf_counter() - t0)
            cpu[p].append(time.process_time() - c0)
    return [{"sampled_s" if samples else "greedy_s": [round(t, 4) for t in wall[p]],
             "cpu_s": [round(t, 4) for t in cpu[p]], "median_s": round(statistics.median(wall[p]), 4),
             "median_cpu_s": round(statistics.median(cpu[p]), 4), "objective": res[p].objective,
             "routes": res[p].routes} for p in paths]


def _check_rows(instances, agent, env_cfg, k: int) -> dict:
    import numpy as np

    from rl import decode as decode_mod
    from rl import fast_decode
    from rl.decode import Rollouts

    plan = Rollouts.plan(True, k, starts=k, augments=9)
    out = []
    for ci in instances:
        cfg = dataclasses.replace(env_cfg, reward_scale=1.0, dynamic_penalty=False,
                                  max_agvs=max(env_cfg.max_agvs, ci.num_agvs),
                                  max_tasks=max(env_cfg.max_tasks, ci.num_tasks))
        starts = np.minimum(plan.start, ci.num_tasks - 1)
        idx = np.zeros(len(plan), dtype=np.int64)
        fast, stats = fast_decode.rollouts(agent, [ci], cfg, idx, plan.greedy, starts, plan.augment, 7, None)
        ref = decode_mod._env_rollouts(agent, [ci], cfg, idx, plan.greedy, starts, plan.augment, 7, None)
        out.append({"instance": ci.instance.name, "rows": len(plan), "guarded": stats["guarded"],
                    "differing_rows": sum(a != b for a, b in zip(fast, ref))})
    return {"instances": len(out), "rows": sum(r["rows"] for r in out),
            "differing_rows": sum(r["differing_rows"] for r in out), "per_instance": out}


def _check_fast(instances, agent, env_cfg) -> dict:
    import numpy as np

    from rl import fast_decode
    from rl.decode import decode

    rows = []
    for ci in instances:
        cfg = dataclasses.replace(env_cfg, reward_scale=1.0, dynamic_penalty=False,
                                  max_agvs=max(env_cfg.max_agvs, ci.num_agvs),
                                  max_tasks=max(env_cfg.max_tasks, ci.num_tasks))
        one = np.ones(1, dtype=bool)
        res, stats = fast_decode.rollouts(agent, [ci], cfg, np.zeros(1, dtype=np.int64), one,
                                          -np.ones(1, dtype=np.int64), None, 0, None, verify=True)
        ref = decode(agent, [ci], env_cfg, fast=False)[0]
        plain = decode(agent, [ci], env_cfg)[0]
        rows.append({"instance": ci.instance.name, "steps": stats["steps"],
                     "same_routes": res[0][0] == ref.routes and plain.routes == ref.routes,
                     "guarded": stats["guarded"], "raw_differing": stats["raw_differing"],
                     "max_abs_logit_diff": stats["max_abs_logit_diff"]})
    return {"instances": len(rows), "differing": sum(not r["same_routes"] for r in rows),
            "raw_differing": sum(r["raw_differing"] for r in rows), "guarded": sum(r["guarded"] for r in rows),
            "max_abs_logit_diff": max(r["max_abs_logit_diff"] for r in rows), "per_instance": rows}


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
    p.add_argument("--env-loop", action="store_true",
                   help="also time the environment loop (decode fast=False) in the same invocation")
    p.add_argument("--check-fast", action="store_true",
                   help="compare the fast loop's greedy plans and logits with the environment loop's instead")
    p.add_argument("--check-rows", type=int, default=0,
                   help="with --check-fast: also a batch of the greedy row, K sampled rows and K starts x 9 "
                        "augmentations per instance, row by row against the environment loop")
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
    if args.check_fast:
        for stem, np_agent, cfg, _ in models:
            print(json.dumps({"model": str(stem), **_check_fast(instances, np_agent, cfg)}))
            if args.check_rows:
                print(json.dumps({"model": str(stem), "check_rows": args.check_rows,
                                  **_check_rows(instances, np_agent, cfg, args.check_rows)}))
        return 0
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
                   "loadavg": os.getloadavg()}
            paths = (True, False) if args.env_loop else (True,)
            timed = _time_greedy(np_agent, ci, cfg, args.repeats, args.samples, args.starts, args.augments, paths)
            row["numpy"] = timed[0]
            if args.env_loop:
                row["numpy_env"] = timed[1]
                row["same_routes_env"] = timed[0]["routes"] == timed[1]["routes"]
                row["speedup_env"] = round(timed[1]["median_cpu_s"] / timed[0]["median_cpu_s"], 1)
            if torch_agent is not None:
                row["torch"] = _time_greedy(torch_agent, ci, cfg, args.repeats, args.samples, args.starts,
                                            args.augments)[0]
                row["torch"]["threads"] = args.threads
                if not args.samples:  # sampled rollouts differ (numpy vs torch generator)
                    row["same_routes"] = row["numpy"]["routes"] == row["torch"]["routes"]
                row["speedup"] = round(row["torch"]["median_s"] / row["numpy"]["median_s"], 1)
            for k in ("numpy", "numpy_env", "torch"):
                row.get(k, {}).pop("routes", None)
            print(json.dumps(row))
    loads["loadavg_end"] = os.getloadavg()
    print(json.dumps(loads))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
