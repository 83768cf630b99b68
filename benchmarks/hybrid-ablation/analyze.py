"""Pairwise table of a bench folder: for each time limit, each solver against a baseline solver.

    python benchmarks/hybrid-ablation/analyze.py DIR [--baseline hybrid] [--reference optima.csv]

Per (time limit, solver): cells, geometric mean of objective / baseline's objective, the baseline's wins / ties /
losses (lower objective wins; ties within 1e-6 relative), Wilcoxon signed-rank p (two-sided, scipy) on the paired
objectives, and with --reference the mean and max gap to the reference values.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import defaultdict
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("--baseline", default="hybrid")
    ap.add_argument("--reference")
    args = ap.parse_args()
    cells = [json.loads(line) for line in (Path(args.folder) / "results.jsonl").open()]
    obj: dict = defaultdict(dict)  # (T, solver) -> instance -> objective (None: no schedule)
    for c in cells:
        t = c["key"].rsplit("T=", 1)[1]
        obj[(t, c["solver"])][c["instance"]] = c["objective"] if c.get("error") is None else None
    ref = {}
    if args.reference:
        for r in csv.DictReader(open(args.reference)):
            v = r.get("optimal_objective") or r.get("objective") or r.get("best_known")
            if v not in (None, ""):
                ref[r["instance"]] = float(v)
    from scipy.stats import wilcoxon

    limits = sorted({t for t, _ in obj}, key=float)
    solvers = sorted({s for _, s in obj})
    print(f"| T | solver | cells | geomean / {args.baseline} | {args.baseline} wins / ties / losses | Wilcoxon p |"
          + (" mean gap | max gap |" if ref else ""))
    print("|---|---|---|---|---|---|" + ("---|---|" if ref else ""))
    for t in limits:
        base = obj.get((t, args.baseline), {})
        for s in solvers:
            mine = obj.get((t, s), {})
            common = [i for i in sorted(mine) if i in base and mine[i] is not None and base[i] is not None]
            if not common:
                continue
            ratios = [mine[i] / base[i] for i in common if base[i] > 0 and mine[i] > 0]
            gm = math.exp(sum(map(math.log, ratios)) / len(ratios)) if ratios else float("nan")
            tol = [1e-6 * max(1.0, abs(base[i])) for i in common]
            w = sum(base[i] < mine[i] - e for i, e in zip(common, tol))
            lo = sum(base[i] > mine[i] + e for i, e in zip(common, tol))
            diffs = [mine[i] - base[i] for i, e in zip(common, tol) if abs(mine[i] - base[i]) > e]
            p = wilcoxon(diffs).pvalue if s != args.baseline and len(diffs) >= 1 else float("nan")
            row = f"| {t} | {s} | {len(common)} | {gm:.4f} | {w} / {len(common) - w - lo} / {lo} | {p:.3g} |"
            if ref:
                gaps = [100 * (mine[i] - ref[i]) / abs(ref[i]) for i in common if i in ref]
                row += f" {sum(gaps) / len(gaps):.3f} % | {max(gaps):.3f} % |" if gaps else " | |"
            print(row)
        missing = {s: sum(v is None for v in obj[(t, s)].values()) for s in solvers if (t, s) in obj}
        if any(missing.values()):
            print(f"(T={t}: cells without a schedule: {missing})")


if __name__ == "__main__":
    main()
