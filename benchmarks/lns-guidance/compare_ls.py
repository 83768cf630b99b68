"""The local search's perturbation choice, random draw against Thompson sampling, on the same files and seeds.

    python benchmarks/lns-guidance/compare_ls.py --time-limit 1 --seeds 0 1 2 --out RESULTS.jsonl FILES/FOLDERS...

Each (file, seed) runs :func:`solvers.local_search.improve` from the
shortest-distance-first plan for ``--time-limit`` seconds (the ``ls``
solver's search) once with ``perturb="random"`` and once with
``perturb="thompson"``, in an order alternated per pair; one JSON line per
run (resumable); then the summary of ``compare.py`` (geometric mean ratio,
wins, Wilcoxon p).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance
from solvers.guidance_train import tuning_files
from solvers.local_search import PERTURBATIONS, improve
from solvers.rule import dispatch_shortest_first

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import summarise  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--time-limit", type=float, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--summary", type=Path)
    ap.add_argument("--min-tasks", type=int, default=15)
    args = ap.parse_args(argv)
    rows = [json.loads(x) for x in args.out.read_text().splitlines()] if args.out.exists() else []
    done = {(r["file"], r["seed"], r["selector"]) for r in rows}
    with args.out.open("a") as out:
        for k, path in enumerate(tuning_files(args.paths)):
            ci = load_instance(path)
            if ci.num_tasks < args.min_tasks or ci.num_agvs < 2:
                continue
            start_plan = dispatch_shortest_first(ci)
            for seed in args.seeds:
                order = list(PERTURBATIONS) if (k + seed) % 2 == 0 else list(reversed(PERTURBATIONS))
                for mode in order:
                    if (str(path), seed, mode) in done:
                        continue
                    stats: dict = {}
                    start = time.monotonic()
                    plan = improve(ci, start_plan, start + args.time_limit, np.random.default_rng(seed),
                                   stats=stats, perturb=mode)
                    ev = evaluate(ci, plan)
                    row = {"file": str(path), "seed": seed, "selector": mode, "time_limit_s": args.time_limit,
                           "objective": ev.objective, "valid": bool(ev.is_valid),
                           "wall_s": round(time.monotonic() - start, 3), "lns_tries": stats["perturbations"],
                           "load1": round(os.getloadavg()[0], 2)}
                    rows.append(row)
                    out.write(json.dumps(row) + "\n")
                    out.flush()
    text = summarise(rows, PERTURBATIONS, baseline="random").replace("mean LNS moves", "mean perturbations")
    print(text)
    if args.summary is not None:
        args.summary.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
