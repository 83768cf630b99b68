"""CPU time of ``hybrid-sched solve FILE --time-limit 30`` with the task cap lifted: what sets MAX_TASKS.

    python benchmarks/large-inputs/task_cap.py [FILE ...]   (default: files/graph-3-50k.json files/over-tasks.json)

Each file is solved in its own process with ``schema.MAX_TASKS`` raised to 100,000 (the caps are module
constants read at parse time), default solver ``hybrid``; the process's user + sys CPU seconds and peak RSS
come from ``os.wait4``. Writes ``task-cap.md`` beside this script.
"""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CODE = ("import sys; from hybrid_sched import schema; schema.MAX_TASKS = 100_000; "
        "from hybrid_sched.cli import console_main; sys.exit(console_main())")


def main(argv: list[str]) -> int:
    files = [Path(a) for a in argv[1:]] or [HERE / "files" / "graph-3-50k.json", HERE / "files" / "over-tasks.json"]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE,
                            check=False).stdout.strip()
    lines = ["# CPU time at and above the task cap", "",
             f"- run: `python benchmarks/large-inputs/task_cap.py {' '.join(argv[1:])}`".replace(" `", "`"),
             f"- {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M UTC}, commit `{commit}`, 2 cores shared (load in the table)",
             "- `hybrid-sched solve FILE --time-limit 30` with `schema.MAX_TASKS` raised to 100,000", "",
             "| file | tasks | wall s | CPU s | peak RSS MB | exit | load |", "|---|---:|---:|---:|---:|---:|---:|"]
    for path in files:
        load = os.getloadavg()[0]
        p = subprocess.Popen([sys.executable, "-c", CODE, "solve", str(path), "--time-limit", "30"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        t0 = dt.datetime.now()
        _, status, ru = os.wait4(p.pid, 0)
        wall = (dt.datetime.now() - t0).total_seconds()
        err = (p.stderr.read().decode().strip().splitlines() or [""])[-1] if p.stderr else ""
        import json

        tasks = len(json.loads(path.read_text())["tasks"])
        lines.append(f"| {path.name} | {tasks:,} | {wall:.2f} | {ru.ru_utime + ru.ru_stime:.2f} | "
                     f"{ru.ru_maxrss / 1024:.0f} | {os.waitstatus_to_exitcode(status)} | {load:.2f} |")
        print(lines[-1], err[:120], file=sys.stderr)
    (HERE / "task-cap.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
