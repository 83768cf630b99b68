"""Every registered solver within its clock and 1 GB: the repro file and small random instances.

Runs ``hybrid-sched solve FILE --solver S --time-limit T`` as a child process
for every solver ``hybrid-sched solvers`` lists, on

- ``tests/data/repro/hard-balance-8-tasks.json`` at T = 2 and T = 5, and
- twelve seeded small instances from ``hybrid-sched generate`` (written to
  ``instances/`` beside this script) covering every constraint mode: balance
  and deadlines each hard, soft and off (the nine pairs), plus a graph map
  with a range limit, a squared tardiness with return legs, and a 10-task
  hard-balance instance with ranges (the repro's shape),

at T = 2, and records per run the wall time (from the fork to the reap), the
child's peak RSS (``os.wait4``'s ``ru_maxrss``), the exit code, the status
and objective of the solution JSON, and the 1-minute load average. A run
passes when it returns within ``1.1 T + 1`` seconds, stays under 1 GB, and
exits 0, 3 (proven infeasible), 4 (unknown) or 2 with a refusal (brute past
its plan cap, mip past its arc cap). Writes ``results.csv`` and
``results.md`` beside this script.

Usage (from the repository root)::

    python benchmarks/exact-bounds/run.py [--solvers a,b,...] [--limits 2] [--only NAME ...]

``$BENCH_COMMIT`` names the commit when the run is made from an exported copy
(``git archive``) rather than a checkout.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
REPRO = ROOT / "tests" / "data" / "repro" / "hard-balance-8-tasks.json"
RSS_CAP_MB = 1024.0
GUARD_S = 60.0
"""Extra seconds past ``1.1 T + 1`` before a run is killed (and recorded as killed)."""

# (name, generate options): every balance x deadlines pair, then three other shapes
INSTANCES: list[tuple[str, list[str]]] = []
_MAPS = ["warehouse", "graph", "euclidean"]
for _i, (_bal, _due) in enumerate([(b, d) for b in ("hard", "soft", "off") for d in ("hard", "soft", "off")]):
    INSTANCES.append((f"b{_bal}-d{_due}", [
        "--map", _MAPS[_i % 3], "--tasks", str(6 + _i % 3), "--agvs", str(2 + _i % 2), "--seed", str(100 + _i),
        "--balance", _bal, "--deadlines", _due, "--zeta", "1.5", "--tightness", "1.5,3.0"]))
INSTANCES += [
    ("graph-range", ["--map", "graph", "--tasks", "8", "--agvs", "3", "--seed", "201", "--max-distance", "150",
                     "--balance", "soft", "--deadlines", "soft", "--w-distance", "0.5"]),
    ("k2-return", ["--map", "warehouse", "--tasks", "8", "--agvs", "2", "--seed", "202", "--k", "2",
                   "--return-to-start", "--balance", "soft", "--deadlines", "soft", "--w-mean-completion", "1"]),
    ("euclid-hardbal-range", ["--map", "euclidean", "--nodes", "8", "--tasks", "10", "--agvs", "3", "--seed", "203",
                              "--balance", "hard", "--zeta", "2", "--deadlines", "off", "--max-distance", "200",
                              "--mu", "1", "--w-distance", "0.5", "--available-at", "0,6"]),
]


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=False).stdout.strip()


def _cli() -> list[str]:
    exe = shutil.which("hybrid-sched")
    return [exe] if exe else [sys.executable, "-m", "hybrid_sched.cli"]


def registered_solvers() -> list[str]:
    out = subprocess.run(_cli() + ["solvers"], capture_output=True, text=True, check=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def make_instances(folder: Path) -> list[tuple[str, Path]]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, opts in INSTANCES:
        path = folder / f"{name}.json"
        subprocess.run(_cli() + ["generate", *opts, "--name", name, "--output", str(path)], check=True)
        out.append((name, path))
    return out


def run_one(path: Path, solver: str, limit: float) -> dict:
    """One CLI solve as a child: wall, peak RSS of that child, exit code, status, objective."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        load = os.getloadavg()[0]
        t0 = time.monotonic()
        proc = subprocess.Popen(_cli() + ["solve", str(path), "--solver", solver, "--time-limit", str(limit),
                                          "--seed", "0"], stdout=out, stderr=err)
        killed = False
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > 1.1 * limit + 1 + GUARD_S:
                proc.kill()
                killed = True
                pid, status, ru = os.wait4(proc.pid, 0)
                break
            time.sleep(0.01)
        wall = time.monotonic() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        text, msg = out.read().decode(errors="replace"), err.read().decode(errors="replace").strip()
    doc = {}
    try:
        doc = json.loads(text) if text.strip() else {}
    except json.JSONDecodeError:
        pass
    rss_mb = ru.ru_maxrss / 1024.0
    code = proc.returncode
    refused = code == 2 and ("cap" in msg or "above" in msg)
    ok = (not killed and wall <= 1.1 * limit + 1 and rss_mb < RSS_CAP_MB
          and (code in (0, 3, 4) or refused))
    runtime = doc.get("runtime_s")
    return {"solver": solver, "time_limit_s": limit, "wall_s": round(wall, 3),
            "runtime_s": None if runtime is None else round(float(runtime), 3), "peak_rss_mb": round(rss_mb, 1),
            "exit": "killed" if killed else code, "status": doc.get("status", "refused" if refused else ""),
            "objective": doc.get("objective"), "bound": doc.get("bound"), "load_1min": round(load, 2),
            "ok": ok, "stderr_last": msg.splitlines()[-1][:160] if msg else ""}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", help="comma-separated solver names (default: every registered one)")
    ap.add_argument("--limits", default="2", help="time limits for the random instances (default 2)")
    ap.add_argument("--repro-limits", default="2,5", help="time limits for the repro file (default 2,5)")
    ap.add_argument("--only", nargs="*", help="instance names to run (default all; 'repro' is the repro file)")
    ap.add_argument("--out", default=str(HERE), help="folder for results.csv / results.md (default: here)")
    args = ap.parse_args(argv)
    solvers = args.solvers.split(",") if args.solvers else registered_solvers()
    cells: list[tuple[str, Path, float]] = []
    if not args.only or "repro" in args.only:
        cells += [("repro", REPRO, float(t)) for t in args.repro_limits.split(",") if t]
    for name, path in make_instances(HERE / "instances"):
        if not args.only or name in args.only:
            cells += [(name, path, float(t)) for t in args.limits.split(",") if t]
    started = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    load_start = os.getloadavg()
    rows = []
    for name, path, limit in cells:
        for solver in solvers:
            row = {"instance": name, **run_one(path, solver, limit)}
            rows.append(row)
            print(f"{name:22s} {solver:14s} T={limit:g} wall={row['wall_s']:.2f} rss={row['peak_rss_mb']:.0f}MB "
                  f"exit={row['exit']} {row['status']} {row['objective']} {'ok' if row['ok'] else 'OVER'}",
                  file=sys.stderr, flush=True)
    load_end = os.getloadavg()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "results.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cmd = "python benchmarks/exact-bounds/run.py" + ("" if argv is None else " " + " ".join(argv))
    if argv is None:
        cmd = "python benchmarks/exact-bounds/run.py " + " ".join(sys.argv[1:])
    bad = [r for r in rows if not r["ok"]]
    lines = [
        "# Exact bounds: every solver within 1.1 T + 1 s and 1 GB",
        "",
        f"- command: `{cmd.strip()}`",
        (f"- started {started}, commit {os.environ.get('BENCH_COMMIT') or _git('rev-parse', '--short', 'HEAD')}"
         f"{' (working tree modified)' if _git('status', '--porcelain', '--untracked-files=no') else ''}"),
        (f"- load average at start {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f}, "
         f"at end {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f} ({os.cpu_count()} cores)"),
        (f"- {len(rows)} runs, {len(rows) - len(bad)} pass, {len(bad)} over "
         "(wall > 1.1 T + 1 s, peak RSS >= 1 GB, killed, or an exit other than 0/3/4/refusal)"),
        (f"- largest wall / (1.1 T + 1): {max(r['wall_s'] / (1.1 * r['time_limit_s'] + 1) for r in rows):.3f}; "
         f"largest peak RSS: {max(r['peak_rss_mb'] for r in rows):.0f} MB; "
         f"runs whose solver runtime passed T: {sum(1 for r in rows if (r['runtime_s'] or 0) > r['time_limit_s'])}"),
        "",
        "`wall s`: fork to reap of the CLI process; `solver s`: the solver's own `runtime_s` (from its",
        "call to its return, so `wall - solver` is start-up, imports, reading and output).",
        "",
        "| instance | solver | T | wall s | solver s | peak RSS MB | exit | status | objective | load | ok |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        objv = "" if r["objective"] is None else f"{r['objective']:.3f}"
        rt = "" if r["runtime_s"] is None else f"{r['runtime_s']:.2f}"
        lines.append(f"| {r['instance']} | {r['solver']} | {r['time_limit_s']:g} | {r['wall_s']:.2f} | {rt} | "
                     f"{r['peak_rss_mb']:.0f} | {r['exit']} | {r['status']} | {objv} | {r['load_1min']} | "
                     f"{'yes' if r['ok'] else '**no**'} |")
    if bad:
        lines += ["", "## Over", ""] + [f"- {r['instance']} {r['solver']} T={r['time_limit_s']:g}: wall "
                                         f"{r['wall_s']} s, {r['peak_rss_mb']} MB, exit {r['exit']}: "
                                         f"{r['stderr_last']}" for r in bad]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
