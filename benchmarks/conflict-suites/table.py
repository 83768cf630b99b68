"""The conflict-suite runs as one markdown table: executed objective, execution delay, conflicts, executor time.

``python benchmarks/conflict-suites/table.py benchmarks/conflict-suites/*/results.jsonl`` prints one row per
instance and solver (every figure read from the bench records, which hold the evaluator's metrics of the
executed solution), the best executed objective of each instance in bold.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict


def main(paths: list[str]) -> None:
    rows = [json.loads(line) for p in paths for line in open(p, encoding="utf-8") if line.strip()]
    by_inst: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_inst[r["instance"]].append(r)
    print("| instance | AGVs x tasks | solver | T (s) | status | executed objective | execution delay | conflicts "
          "| executor s | wall s |")
    print("| --- | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for inst in sorted(by_inst, key=lambda n: (n.split("-")[1], int(n.split("-a")[1].split("-")[0]), n)):
        recs = sorted(by_inst[inst], key=lambda r: (r["solver"], r["time_limit_s"]))
        valid = [r["objective"] for r in recs if r["status"] in ("optimal", "feasible")]
        best = min(valid) if valid else None
        for r in recs:
            m = r.get("metrics") or {}
            ex = (r.get("stats") or {}).get("execution") or {}
            obj = r.get("objective")
            cell = "" if obj is None else f"{obj:.6g}"
            if obj is not None and obj == best:
                cell = f"**{cell}**"
            delay = m.get("execution_delay")
            print(f"| {inst} | {r['num_agvs']} x {r['num_tasks']} | {r['solver']} | {r['time_limit_s']:g} "
                  f"| {r['status']} | {cell} | {'' if delay is None else f'{delay:.6g}'} "
                  f"| {m.get('conflicts', '')} | {ex.get('runtime_s', 0):.1f} | {r.get('wall_s') or 0:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
