"""Old tree against this tree, the same decode calls in turn: two worker processes (one per tree), each with the
policy and instances loaded, asked for one call at a time, old then new, ``--repeats`` rounds.

    python benchmarks/rl-inference/compare.py --old /tmp/old-tree INSTANCE.json [...] [--repeats 9]
        [--mode greedy|cold|starts|samples] [--starts 20 --augments 8] [--samples 64]

``greedy``: ``decode(agent, [ci], cfg)`` on an instance already decoded once (what a solver pays per call after
its first); ``cold``: the same on a freshly compiled instance (its first decode: distance rows, encoder, every
per-instance array); ``starts``: the multi-start batch (``starts=min(K, n), augments=A``); ``samples``: a batch
of ``K`` sampled rows (``greedy=False``, seed 0). One JSON line per instance and mode: per tree the wall and
process CPU seconds of every call, their medians and minima, the objective, and whether both trees built the
same plan; ``loadavg`` before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

WORKER = r"""
import json, sys, time
from hybrid_sched.instance import load_instance
from rl.decode import decode
from rl.np_policy import load_policy
from rl.solver import DEFAULT_CHECKPOINT

agent, cfg = load_policy(DEFAULT_CHECKPOINT)
cache = {}
print(json.dumps({"ready": True}), flush=True)
for line in sys.stdin:
    req = json.loads(line)
    path, mode = req["instance"], req["mode"]
    if mode == "cold" or path not in cache:
        cache[path] = load_instance(path)
    ci = cache[path]
    kw = {}
    if mode == "starts":
        kw = {"starts": min(req["starts"], ci.num_tasks), "augments": req["augments"]}
    elif mode == "samples":
        kw = {"greedy": False, "samples": req["samples"]}
    if req.get("warm"):
        decode(agent, [ci], cfg, seed=0, **kw)
    t0, c0 = time.perf_counter(), time.process_time()
    res = decode(agent, [ci], cfg, seed=0, **kw)[0]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"wall": wall, "cpu": cpu, "objective": res.objective, "routes": res.routes}), flush=True)
"""


def _worker(tree: str | None) -> subprocess.Popen:
    env = dict(os.environ)
    if tree:
        env["PYTHONPATH"] = tree
    p = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env=env, cwd=tree or None)
    assert json.loads(p.stdout.readline())["ready"]
    return p


def _ask(p: subprocess.Popen, req: dict) -> dict:
    p.stdin.write(json.dumps(req) + "\n")
    p.stdin.flush()
    return json.loads(p.stdout.readline())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("instances", nargs="+")
    ap.add_argument("--old", required=True, help="root of the old tree (its modules on PYTHONPATH)")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--mode", choices=("greedy", "cold", "starts", "samples"), default="greedy")
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--augments", type=int, default=8)
    ap.add_argument("--samples", type=int, default=64)
    args = ap.parse_args()
    trees = {"old": _worker(args.old), "new": _worker(None)}
    for path in args.instances:
        path = os.path.abspath(path)
        req = {"instance": path, "mode": args.mode, "starts": args.starts, "augments": args.augments,
               "samples": args.samples}
        row = {"instance": os.path.basename(path), "mode": args.mode, "repeats": args.repeats,
               "loadavg_before": os.getloadavg()}
        if args.mode == "starts":
            row.update(starts=args.starts, augments=args.augments)
        if args.mode == "samples":
            row["samples"] = args.samples
        got = {k: [] for k in trees}
        for p in trees.values():  # one untimed call each (warm: the instance decoded once before)
            _ask(p, {**req, "warm": args.mode != "cold"})
        for _ in range(args.repeats):
            for k, p in trees.items():
                got[k].append(_ask(p, req))
        for k, runs in got.items():
            wall, cpu = [r["wall"] for r in runs], [r["cpu"] for r in runs]
            row[k] = {"wall_s": [round(t, 4) for t in wall], "cpu_s": [round(t, 4) for t in cpu],
                      "median_wall_s": round(statistics.median(wall), 4), "min_wall_s": round(min(wall), 4),
                      "median_cpu_s": round(statistics.median(cpu), 4), "min_cpu_s": round(min(cpu), 4),
                      "objective": runs[-1]["objective"]}
        row["same_plan"] = all(a["routes"] == b["routes"] for a, b in zip(got["old"], got["new"]))
        row["cpu_ratio"] = round(row["old"]["median_cpu_s"] / row["new"]["median_cpu_s"], 2)
        row["loadavg_after"] = os.getloadavg()
        print(json.dumps(row), flush=True)
    for p in trees.values():
        p.stdin.close()
        p.wait()


if __name__ == "__main__":
    main()
