"""Gaps to the proven optima per solver of one or more bench runs, over its valid plans (mean, max, proven count,
instances above 0.01 %), and each solver's wins / ties / losses against ``ls`` of the same run (ties within 1e-9
relative).

Usage (repository root): python benchmarks/whole-beside/gaps.py RUN_DIR [RUN_DIR ...]
Optima: every ``optima.csv`` under instances/ (the one reader, hybrid_sched.references.read_optima).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hybrid_sched.references import read_optima


def main(argv: list[str]) -> int:
    optima: dict[str, float] = {}
    for table in Path("instances").rglob("optima.csv"):
        optima.update(read_optima(table))
    for run in argv:
        cells: dict[str, dict[str, tuple[float, str]]] = {}
        for line in (Path(run) / "results.jsonl").read_text().splitlines():
            rec = json.loads(line)
            if rec.get("objective") is not None:
                cells.setdefault(rec["key"].split("|")[1], {})[rec["instance"]] = (rec["objective"], rec["status"])
        print(f"## {run}")
        for solver, rows in cells.items():
            gaps = {i: 100 * (obj / optima[i] - 1) for i, (obj, status) in rows.items()
                    if i in optima and status in ("optimal", "feasible")}  # valid plans only, as the bench summary
            above = sorted(((round(g, 2), i) for i, g in gaps.items() if g > 0.01), reverse=True)
            proven = sum(status == "optimal" for _, status in rows.values())
            line = (f"{solver}: {len(gaps)} valid with optima, mean gap {sum(gaps.values()) / len(gaps):.3f} %, "
                    f"max {max(gaps.values()):.2f} %, proven {proven}, above 0.01 %: {above}")
            base = cells.get("ls")
            if base is not None and solver != "ls":
                both = [i for i in rows if i in base]
                tol = [1e-9 * max(1.0, abs(base[i][0])) for i in both]
                wins = sum(rows[i][0] < base[i][0] - t for i, t in zip(both, tol))
                losses = sum(rows[i][0] > base[i][0] + t for i, t in zip(both, tol))
                line += f"; against ls {wins} / {len(both) - wins - losses} / {losses}"
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
