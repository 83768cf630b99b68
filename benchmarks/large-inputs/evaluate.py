"""``hybrid-sched evaluate`` on the solutions of the large files: wall, CPU, peak RSS, exit code.

    python benchmarks/large-inputs/evaluate.py [--files DIR] [--only NAME,...]

For each file: ``hybrid-sched solve FILE --solver rule --time-limit 60 --output SOL`` (node paths
included when they fit the limit), then ``hybrid-sched evaluate FILE SOL``, each measured as in
``run.py``. Writes ``evaluate.md`` and ``evaluate.csv`` beside this script.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run import ENTRY, HERE, run_one


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", default=str(HERE / "files"))
    ap.add_argument("--only", default="euclid-10k,grid-200k-2k")
    args = ap.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE,
                            check=False).stdout.strip()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.only.split(","):
            path = Path(args.files) / f"{name}.json"
            sol = Path(tmp) / f"{name}.solution.json"
            for sub in (["solve", str(path), "--solver", "rule", "--time-limit", "60", "--output", str(sol)],
                        ["evaluate", str(path), str(sol), "--output", str(Path(tmp) / "report.json")]):
                load = os.getloadavg()[0]
                res = run_one([sys.executable, "-c", ENTRY, *sub], 8 << 30, kill_after=180.0)
                extra = ""
                if sub[0] == "solve" and sol.exists():
                    doc = json.loads(sol.read_text())
                    steps = sum(len(t.get("path", [])) for r in doc["routes"] for t in r["tasks"])
                    extra = f"{sol.stat().st_size:,} bytes, {steps:,} path nodes"
                rows.append({"file": name, "command": "hybrid-sched " + " ".join(sub).replace(tmp + "/", "")
                             .replace(args.files + "/", ""), **res, "load1": round(load, 2), "solution": extra})
                print(rows[-1], file=sys.stderr)
    with (HERE / "evaluate.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["# evaluate on the large files", "",
             f"- run: `python benchmarks/large-inputs/evaluate.py {' '.join(argv or sys.argv[1:])}`".replace(" `", "`"),
             f"- {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M UTC}, commit `{commit}`, 2 cores shared (load in the table)",
             "",
             "| file | command | wall s | CPU s | peak RSS MB | exit | load | solution file | stderr (last line) |",
             "|---|---|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        lines.append(f"| {r['file']} | `{r['command']}` | {r['wall_s']:.2f} | {r['cpu_s']:.2f} | "
                     f"{r['peak_rss_mb']:.0f} | {r['exit']} | {r['load1']:.2f} | {r['solution']} | "
                     f"{r['stderr_last'][:100]} |")
    (HERE / "evaluate.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
