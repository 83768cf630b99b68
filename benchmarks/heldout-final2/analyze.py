"""Print the figures of docs/results.md "Held-out test suites" from this folder's runs.

The default ``hybrid`` (no policy) ran as ``hybrid-nopolicy`` in t50, t200 and t1000-60s, where ``hybrid`` was
today's ``hybrid-policy`` (the policy's greedy start at <= 0.1 s per task): its comparisons are each folder's
``compare-default.md`` (``--candidate hybrid-nopolicy``). In t200-60s (0.3 s per task) that ``hybrid`` took no
policy, so it is the default there (``compare-hybrid.md``).

    python benchmarks/heldout-final2/analyze.py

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


def small(run: str) -> None:
    path = HERE / run / "results.jsonl"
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


def comparisons(run: str, name: str = "compare-hybrid.md") -> None:
    path = HERE / run / name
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
    print("# the default (hybrid-nopolicy in t50, t200, t1000-60s; hybrid in t200-60s)")
    for run in ("t50", "t200", "t1000-60s"):
        comparisons(run, "compare-default.md")
    comparisons("t200-60s")
    print("# the policy's start (then named hybrid, now hybrid-policy) against the default, and ablation-t50")
    for run in ("t50", "t200", "t1000-60s", "ablation-t50"):
        comparisons(run)
