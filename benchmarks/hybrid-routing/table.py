"""Print the per-instance objectives of a bench folder's results.jsonl (one row per instance, one column per solver)."""

import collections
import json
import math
import sys

for folder in sys.argv[1:]:
    rows = [json.loads(line) for line in open(f"{folder}/results.jsonl")]
    table = collections.defaultdict(dict)
    for r in rows:
        table[r["instance"]][r["solver"]] = r.get("objective")
    solvers = sorted({s for v in table.values() for s in v})
    print(f"\n{folder} (time limit {rows[0]['time_limit_s']} s)\n")
    print("| instance | " + " | ".join(solvers) + " |")
    print("|---" * (len(solvers) + 1) + "|")
    for inst, v in sorted(table.items()):
        print(f"| {inst} | " + " | ".join(f"{v[s]:.6g}" if v.get(s) is not None else "-" for s in solvers) + " |")
    if "hybrid-routing" in solvers or "hybrid-norouting" in solvers:
        cand, base = ("hybrid-routing", "hybrid") if "hybrid-routing" in solvers else ("hybrid", "hybrid-norouting")
        logs = [math.log(v[cand] / v[base]) for v in table.values() if v.get(cand) and v.get(base)]
        print(f"\n{cand} / {base}: geometric mean {math.exp(sum(logs) / len(logs)):.4f}, "
              f"lower on {sum(x < -1e-12 for x in logs)}, higher on {sum(x > 1e-12 for x in logs)} of {len(logs)}")
