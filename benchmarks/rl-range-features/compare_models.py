"""The `rl` solver with two or more models on suites without optima: objectives instance by instance.

``python benchmarks/rl-range-features/compare_models.py --time-limit 2 --out FILE.csv --model A --model B SUITE...``
The models take turns on each instance (they share the load); the CSV holds one row per instance and model, the
summary (wins / ties / losses and geometric mean ratio against the first model) goes to stdout as JSON lines."""

import argparse
import csv
import json
import math
import os
from pathlib import Path

from hybrid_sched.instance import load_instance
from rl.solver import RlSolver
from solvers import Budget

p = argparse.ArgumentParser()
p.add_argument("suites", nargs="+")
p.add_argument("--model", action="append", required=True)
p.add_argument("--time-limit", type=float, default=2.0)
p.add_argument("--out", required=True)
a = p.parse_args()
solvers = {m: RlSolver(checkpoint=m) for m in a.model}
rows = []
load0 = os.getloadavg()
for suite in a.suites:
    for f in sorted(Path(suite).glob("*.json")):
        ci = load_instance(f)
        for m, s in solvers.items():
            sol = s.solve(ci, Budget(time_limit_s=a.time_limit), seed=0)
            ev = sol.evaluation
            rows.append({"model": m, "instance": ci.instance.name, "objective": ev.objective,
                         "violations": len(ev.violations), "samples_run": sol.stats.get("samples_run"),
                         "runtime_s": round(sol.runtime_s, 3)})
with open(a.out, "w", newline="", encoding="utf-8") as fh:
    w = csv.DictWriter(fh, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
base = {r["instance"]: r for r in rows if r["model"] == a.model[0]}
for m in a.model:
    mine = [r for r in rows if r["model"] == m]
    key = lambda r: (r["violations"], r["objective"])  # noqa: E731
    wins = sum(key(r) < key(base[r["instance"]]) for r in mine)
    losses = sum(key(r) > key(base[r["instance"]]) for r in mine)
    logs = [math.log(r["objective"] / base[r["instance"]]["objective"]) for r in mine
            if r["objective"] > 0 and base[r["instance"]]["objective"] > 0]
    print(json.dumps({"model": m, "instances": len(mine), "wins": wins, "ties": len(mine) - wins - losses,
                      "losses": losses, "geomean_vs_first": round(math.exp(sum(logs) / len(logs)), 4),
                      "loadavg_start": [round(x, 2) for x in load0],
                      "loadavg_end": [round(x, 2) for x in os.getloadavg()]}))
