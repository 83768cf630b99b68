"""Print the tables of docs/results.md "Held-out test suites" from this folder's runs.

    python benchmarks/heldout-final/analyze.py

Gaps are ``(F - F*) / |F*|`` against ``instances/test/small/optima.csv``; a plan that breaks a hard constraint is
counted apart. The comparisons come from each run's ``compare-hybrid.md`` (``hybrid_sched.bench.compare``).
"""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def small(run: str, here: Path = HERE) -> None:
    path = here / run / "results.jsonl"
    if not path.is_file():
        print(f"{run}: not run")
        return
    ref = {r["instance"]: float(r["optimal_objective"])
           for r in csv.DictReader(open(ROOT / "instances/test/small/optima.csv"))}
    rows = [json.loads(line) for line in open(path)]
    for solver in sorted({r["solver"] for r in rows}):
        cells = [r for r in rows if r["solver"] == solver]
        valid = [r for r in cells if not r.get("violations")]
        gaps = [100 * (r["objective"] - ref[r["instance"]]) / abs(ref[r["instance"]]) for r in valid]
        if not gaps:
            continue
        print(f"{run} {solver}: {len(cells)} cells, {len(cells) - len(valid)} with a broken hard constraint; "
              f"mean gap {statistics.mean(gaps):.3f} %, median {statistics.median(gaps):.3f} %, "
              f"max {max(gaps):.2f} %, above 3 %: {sum(g > 3 for g in gaps)}, "
              f"claimed optimal: {sum(r['status'] == 'optimal' for r in cells)}")


def comparisons(run: str, here: Path = HERE, name: str = "compare-hybrid.md") -> None:
    path = here / run / name
    if not path.is_file():
        print(f"{run}: no comparison")
        return
    for line in path.read_text().splitlines():
        if line.startswith("| t") and "hybrid" in line:
            cols = [c.strip() for c in line.strip("|").split("|")]
            suite, limit, _, other, n, wins, ties, losses = cols[:8]
            ratio, p, meets = cols[14], cols[15], cols[16]
            print(f"{run}: {suite} {limit} s vs {other}: {ratio}, {wins} / {ties} / {losses} of {n}, p = {p}, "
                  f"meets: {meets}")


if __name__ == "__main__":
    small("small-2s")
    small("small-2s-busy")
    for run in ("t50", "t200", "t200-60s", "t1000-60s", "ablation-t50"):
        comparisons(run)
