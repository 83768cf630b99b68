"""Writes instances/tiny/optima.csv: the brute-force optimum of every tiny instance.

Run from the repository root: ``python instances/tiny/make_optima.py``. Each row's
``command`` column is the exact command whose solution JSON gave the row.
"""

import csv
import json
import subprocess
import sys
from pathlib import Path

FOLDER = Path("instances/tiny")
STATUS_OF_EXIT = {0: "optimal", 3: "infeasible"}


def main() -> int:
    rows = []
    for path in sorted(FOLDER.glob("*.json")):
        command = ["hybrid-sched", "solve", str(path), "--solver", "brute", "--time-limit", "60", "--no-paths"]
        proc = subprocess.run(command, capture_output=True, text=True)
        if proc.returncode not in STATUS_OF_EXIT:
            sys.stderr.write(f"{path}: exit {proc.returncode}: {proc.stderr}")
            return 1
        sol = json.loads(proc.stdout)
        if sol["status"] != STATUS_OF_EXIT[proc.returncode]:
            sys.stderr.write(f"{path}: status {sol['status']} with exit {proc.returncode}\n")
            return 1
        inst = json.loads(path.read_text())
        objective = "" if sol["objective"] is None else repr(sol["objective"])
        rows.append({"instance": path.stem, "num_tasks": len(inst["tasks"]), "num_agvs": len(inst["agvs"]),
                     "status": sol["status"], "optimal_objective": objective, "command": " ".join(command)})
        sys.stderr.write(f"{path.stem}: {sol['status']} {objective} ({sol['runtime_s']:.2f} s)\n")
    with (FOLDER / "optima.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
