"""``python benchmarks/hybrid-split/summary.py before.jsonl after.jsonl``: per variant, the cells whose
status differs, the objectives (mean, and how many cells are lower / equal / higher after the split)."""

from __future__ import annotations

import json
import sys
from collections import defaultdict


def _read(path):
    return {(r["solver"], r["instance"]): r for r in map(json.loads, open(path, encoding="utf-8"))}


def main(argv):
    before, after = _read(argv[0]), _read(argv[1])
    rows = defaultdict(lambda: {"cells": 0, "status_diff": 0, "lower": 0, "equal": 0, "higher": 0,
                                "mean_before": 0.0, "mean_after": 0.0, "wall_max_after": 0.0})
    for key in sorted(set(before) & set(after)):
        b, a = before[key], after[key]
        r = rows[key[0]]
        r["cells"] += 1
        r["status_diff"] += b["status"] != a["status"]
        rel = (a["objective"] - b["objective"]) / max(1.0, abs(b["objective"]))
        r["lower" if rel < -1e-9 else "higher" if rel > 1e-9 else "equal"] += 1
        r["mean_before"] += b["objective"]
        r["mean_after"] += a["objective"]
        r["wall_max_after"] = max(r["wall_max_after"], a["wall_s"])
    print("| variant | cells | status differs | after lower / equal / higher | mean before | mean after | "
          "max wall after (s) |")
    print("|---|---|---|---|---|---|---|")
    for name, r in sorted(rows.items()):
        n = r["cells"]
        print(f"| {name} | {n} | {r['status_diff']} | {r['lower']} / {r['equal']} / {r['higher']} | "
              f"{r['mean_before'] / n:.4f} | {r['mean_after'] / n:.4f} | {r['wall_max_after']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
