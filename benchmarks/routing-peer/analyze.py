"""Tables of benchmarks/routing-peer/results.jsonl: mean objective and geometric-mean ratios per suite and limit.

Usage: python benchmarks/routing-peer/analyze.py [results.jsonl]
"""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from pathlib import Path

path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("results.jsonl")
cells = defaultdict(dict)  # (suite, T) -> {(instance, variant): record}
for line in path.read_text().splitlines():
    r = json.loads(line)
    suite = r["instance"].split("-")[0]
    cells[(suite, r["T"])][(r["instance"], r["variant"])] = r

for (suite, t), recs in sorted(cells.items()):
    variants = sorted({v for _, v in recs})
    instances = sorted({i for i, _ in recs})
    print(f"\n## {suite}, T = {t:g} s ({len(instances)} instances)\n")
    print("| variant | mean objective | max wall_s | statuses |")
    print("| --- | --- | --- | --- |")
    for v in variants:
        rs = [recs[(i, v)] for i in instances if (i, v) in recs]
        sts = ",".join(sorted({r["status"] for r in rs}))
        mean = sum(r["objective"] for r in rs) / len(rs)
        print(f"| {v} | {mean:,.1f} | {max(r['wall_s'] for r in rs):.2f} | {sts} |")
    print("\n| ratio (geometric mean over instances) | value | wins / ties / losses |")
    print("| --- | --- | --- |")
    for a, b in (("new", "old"), ("new", "rule"), ("new", "ls"), ("old", "rule"), ("old", "ls")):
        pairs = [(recs[(i, a)]["objective"], recs[(i, b)]["objective"]) for i in instances
                 if (i, a) in recs and (i, b) in recs]
        if not pairs:
            continue
        g = math.exp(sum(math.log(x / y) for x, y in pairs) / len(pairs))
        w = sum(x < y * (1 - 1e-9) for x, y in pairs)
        ties = sum(abs(x - y) <= 1e-9 * y for x, y in pairs)
        print(f"| {a} / {b} | {g:.4f} | {w} / {ties} / {len(pairs) - w - ties} |")
    starts = defaultdict(int)
    for (_, v), r in recs.items():
        if v == "new":
            starts[(r.get("plan_from"), r.get("first_solution_s") is not None)] += 1
    print(f"\nnew: plan_from counts {dict(starts)}")
