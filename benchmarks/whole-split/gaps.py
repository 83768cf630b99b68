"""Mean and max gap to the proven optima per solver of bench run folders.

    python benchmarks/whole-split/gaps.py OPTIMA.csv RUN_DIR...
"""

import csv
import json
import sys


def main() -> None:
    with open(sys.argv[1]) as fh:
        ref = {r["instance"]: float(r["optimal_objective"]) for r in csv.DictReader(fh)}
    for run in sys.argv[2:]:
        with open(run + "/results.jsonl") as fh:
            rows = [json.loads(line) for line in fh]
        for solver in sorted({r["solver"] for r in rows}):
            cells = [r for r in rows if r["solver"] == solver]
            gaps = [(r["objective"] - ref[r["instance"]]) / abs(ref[r["instance"]]) * 100 for r in cells]
            proven = sum(r["status"] == "optimal" for r in cells)
            print(run, solver, len(gaps), f"mean {sum(gaps) / len(gaps):.3f} max {max(gaps):.2f} optimal {proven}",
                  [round(x, 1) for x in gaps if x > 0.01])


if __name__ == "__main__":
    main()
