"""Run ``validate`` and ``solve --time-limit T`` on the large files; record wall time, peak RSS, exit code.

    python benchmarks/large-inputs/run.py [--files DIR] [--out DIR] [--solvers hybrid,rule,...] [--limits 2]
                                          [--ten grid-200k-2k] [--only NAME,...] [--cap-gb 8]

Each command runs as its own process (``python -m hybrid_sched.cli ...``, the console script's code path:
``console_main``), waited with ``os.wait4`` so that the peak RSS (``ru_maxrss``) is that process's own.
A safety address-space cap (``--cap-gb``, default 8) keeps a runaway command from taking the machine down;
a command killed by it shows as a non-zero exit with its stderr tail. Results go to ``OUT/results.csv``
(one row per command) and ``OUT/results.md`` (the table, the commit, the date and the load average).
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FILES = ("euclid-10k", "grid-1m-50k", "graph-100k-100", "graph-3-50k", "grid-200k-2k", "over-tasks", "over-cells")
ENTRY = "import sys; from hybrid_sched.cli import console_main; sys.exit(console_main())"


def run_one(cmd: list[str], cap_bytes: int, kill_after: float) -> dict:
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap_bytes, cap_bytes))

    t0 = time.monotonic()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=limit)  # noqa: PLW1509 (no threads here)
    killed = False
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - t0 > kill_after:
            p.kill()
            killed = True
            pid, status, ru = os.wait4(p.pid, 0)
            break
        time.sleep(0.01)
    wall = time.monotonic() - t0
    err = p.stderr.read().decode("utf-8", "replace").strip().splitlines() if p.stderr else []
    code = os.waitstatus_to_exitcode(status)
    return {"wall_s": round(wall, 3), "cpu_s": round(ru.ru_utime + ru.ru_stime, 3),
            "peak_rss_mb": round(ru.ru_maxrss / 1024, 1), "exit": code,
            "killed": killed, "stderr_last": (err[-1] if err else "")[:160]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", default=str(HERE / "files"))
    ap.add_argument("--out", default=str(HERE))
    ap.add_argument("--solvers", default="hybrid")
    ap.add_argument("--limits", default="2")
    ap.add_argument("--ten", default="grid-200k-2k", help="files also solved at --time-limit 10 (comma list; 'all')")
    ap.add_argument("--only", default="", help="only these files (comma list)")
    ap.add_argument("--cap-gb", type=float, default=8.0)
    ap.add_argument("--tag", default="", help="label of this run in results.md")
    ap.add_argument("--name", default="results", help="basename of the .csv and .md written into --out")
    args = ap.parse_args(argv)
    names = [n for n in FILES if not args.only or n in args.only.split(",")]
    cap = int(args.cap_gb * 2**30)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE, check=False).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "hybrid_sched", "solvers", "rl"],
                           capture_output=True, text=True, cwd=HERE, check=False).stdout.strip()
    rows = []
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    for name in names:
        path = Path(args.files) / f"{name}.json"
        if not path.exists():
            print(f"missing {path} (run make.py)", file=sys.stderr)
            return 2
        jobs = [(["validate", str(path)], None, "-")]
        for solver in args.solvers.split(","):
            limits = [float(x) for x in args.limits.split(",")]
            if args.ten == "all" or name in args.ten.split(","):
                limits = sorted(set(limits) | {10.0})
            for t in limits:
                jobs.append((["solve", str(path), "--solver", solver, "--time-limit", f"{t:g}"], t, solver))
        for sub, t, solver in jobs:
            cmd = [sys.executable, "-c", ENTRY, *sub]
            load = os.getloadavg()[0]
            bound = None if t is None else 1.1 * t + 1.0
            res = run_one(cmd, cap, kill_after=(bound or 3.0) + 60.0)
            row = {"file": name, "size_bytes": path.stat().st_size, "command": "hybrid-sched " + " ".join(sub),
                   "solver": solver, "time_limit": "" if t is None else t,
                   "bound_s": "" if bound is None else round(bound, 2), **res, "load1": round(load, 2),
                   "within": "" if bound is None else res["wall_s"] <= bound}
            rows.append(row)
            print(f"{name:16s} {' '.join(sub[:1] + sub[2:]):40s} {res['wall_s']:8.2f} s cpu {res['cpu_s']:6.2f} "
                  f"{res['peak_rss_mb']:9.1f} MB "
                  f"exit {res['exit']:3d} load {load:.2f}  {res['stderr_last'][:90]}", file=sys.stderr, flush=True)
    csv_path = out / f"{args.name}.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"# large inputs {args.tag}".rstrip(), "",
             f"- run: `python benchmarks/large-inputs/run.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
             .replace("  ", " "),
             f"- started {started}, commit `{commit}`" + (" (+ uncommitted changes)" if dirty else ""),
             f"- machine: {os.cpu_count()} cores; load average at the start of each command in the table",
             f"- safety cap: address space {args.cap_gb:g} GiB per command", "",
             "| file | command | wall s | CPU s | bound s | peak RSS MB | exit | load | stderr (last line) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['file']} | `{r['command'].replace(str(Path(args.files)) + '/', '')}` | {r['wall_s']:.2f} | "
                     f"{r['cpu_s']:.2f} | {r['bound_s']} | {r['peak_rss_mb']:.0f} | "
                     f"{r['exit']}{' (killed)' if r['killed'] else ''} | "
                     f"{r['load1']:.2f} | {r['stderr_last'].replace('|', '/')[:120]} |")
    (out / f"{args.name}.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {csv_path} and {out / (args.name + '.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
