"""Two or more rl checkpoints on one suite, instance by instance in turn (so they share the load).

``python benchmarks/rl-quality/compare_models.py SUITE_DIR --model A --model B [--time-limit 2] [--out FILE.csv]``
(a model ``STEM@T`` samples at softmax temperature ``T``)

Per instance and model: the ``rl`` solver (its defaults) at ``--time-limit`` and the plain greedy rollout, each
scored by the evaluator (``plan_key``: broken hard constraints first). Prints one JSON line per model: the mean
gap to the proven optimum where the suite has ``optima.csv``, the mean ratio of its objective to the first
model's, wins / losses against the first model (``plan_key``), and the load average.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("suite")
    p.add_argument("--model", action="append", required=True)
    p.add_argument("--time-limit", type=float, default=2.0)
    p.add_argument("--out")
    a = p.parse_args(argv)

    from hybrid_sched.evaluator import evaluate, plan_key
    from hybrid_sched.instance import load_instance
    from hybrid_sched.references import read_optima
    from rl.decode import decode
    from rl.np_policy import load_policy
    from rl.solver import RlSolver
    from solvers import Budget

    folder = Path(a.suite)
    optima = read_optima(folder / "optima.csv") if (folder / "optima.csv").is_file() else {}
    files = sorted(q for q in folder.glob("*.json") if not q.name.endswith(".expected.json"))
    instances = [load_instance(f) for f in files]
    def solver(spec: str):  # STEM or STEM@TEMPERATURE
        stem, _, t = spec.partition("@")
        return RlSolver(checkpoint=stem, temperature=float(t or 1.0)), load_policy(stem)

    models = [(m, *solver(m)) for m in a.model]
    load0 = os.getloadavg()
    rows = []
    for ci in instances:
        for stem, solver, (agent, cfg) in models:
            t0 = time.perf_counter()
            sol = solver.solve(ci, Budget(time_limit_s=a.time_limit), seed=0)
            wall = time.perf_counter() - t0
            g = decode(agent, [ci], cfg, greedy=True)[0]
            ge = evaluate(ci, g.routes)
            rows.append({"model": stem, "instance": ci.instance.name, "optimum": optima.get(ci.instance.name),
                         "rl": sol.evaluation.objective, "rl_key": plan_key(sol.evaluation),
                         "rl_violations": len(sol.evaluation.violations), "rl_wall_s": round(wall, 3),
                         "samples_run": sol.stats.get("samples_run"), "greedy": ge.objective,
                         "greedy_key": plan_key(ge), "greedy_violations": len(ge.violations)})
    load1 = os.getloadavg()
    first = {r["instance"]: r for r in rows if r["model"] == a.model[0]}
    for stem in a.model:
        mine = [r for r in rows if r["model"] == stem]
        out = {"suite": str(folder), "model": stem, "time_limit_s": a.time_limit, "instances": len(mine)}
        for key in ("rl", "greedy"):
            gaps = [(r[key] - r["optimum"]) / r["optimum"] for r in mine
                    if r["optimum"] and not r[f"{key}_violations"]]
            out[f"{key}/mean_gap"] = round(sum(gaps) / len(gaps), 5) if gaps else None
            out[f"{key}/with_violations"] = sum(bool(r[f"{key}_violations"]) for r in mine)
            ratios = [r[key] / first[r["instance"]][key] for r in mine if first[r["instance"]][key] > 0]
            out[f"{key}/mean_ratio_to_first"] = round(sum(ratios) / len(ratios), 5) if ratios else None
            out[f"{key}/better_than_first"] = sum(r[f"{key}_key"] < first[r["instance"]][f"{key}_key"] for r in mine)
            out[f"{key}/worse_than_first"] = sum(r[f"{key}_key"] > first[r["instance"]][f"{key}_key"] for r in mine)
        out["mean_samples_run"] = round(sum(r["samples_run"] or 0 for r in mine) / len(mine), 1)
        out["loadavg_start"] = [round(x, 2) for x in load0]
        out["loadavg_end"] = [round(x, 2) for x in load1]
        print(json.dumps(out), flush=True)
    if a.out:
        with open(a.out, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=[k for k in rows[0] if not k.endswith("_key")], extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
