"""Local search alone from the rule plan (seed 0) for 0.25 / 0.5 / 1.0 / 1.5 s on each tuning small instance.

    python benchmarks/whole-split/ls_curve.py

Prints the instances not at their proven optimum at some limit (gaps in per cent), then per limit the mean and max
gap and how many reached the optimum.
"""

import csv
import glob
import time

import numpy as np

from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance
from solvers.local_search import improve
from solvers.rule import dispatch_shortest_first

LIMITS = (0.25, 0.5, 1.0, 1.5)


def main() -> None:
    with open("instances/tuning/small/optima.csv") as fh:
        ref = {r["instance"]: float(r["optimal_objective"]) for r in csv.DictReader(fh)}
    gaps: dict[float, list[float]] = {t: [] for t in LIMITS}
    for path in sorted(glob.glob("instances/tuning/small/*.json")):
        ci = load_instance(path)
        name = path.split("/")[-1][:-5]
        rule = dispatch_shortest_first(ci)
        row = []
        for limit in LIMITS:
            out = improve(ci, rule, time.monotonic() + limit, np.random.default_rng(0))
            gap = (evaluate(ci, out).objective - ref[name]) / abs(ref[name]) * 100
            gaps[limit].append(gap)
            row.append(round(gap, 2))
        if max(row) > 0.01:
            print(name, row)
    for limit in LIMITS:
        g = gaps[limit]
        print(limit, "mean", round(float(np.mean(g)), 3), "max", round(max(g), 2), "at opt", sum(x < 1e-6 for x in g))


if __name__ == "__main__":
    main()
