"""Time of the JSON nesting-depth guard on a 16 MB instance-like text: the former character loop
(copied here as it was in hybrid_sched/jsonio.py before the vectorised scan) against
hybrid_sched.jsonio._max_depth, and the whole guarded parse against plain json.loads.

Usage: python benchmarks/json-guard/depth_scan.py  (writes benchmarks/json-guard/results.md)
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

from hybrid_sched import jsonio


def loop_depth(text: str) -> int:
    """The former scan: one Python step per character."""
    depth = best = 0
    in_str = escape = False
    for ch in text:
        if in_str:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


def best_of(fn, text: str, runs: int = 3) -> tuple[float, object]:
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn(text)
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    doc = {"tasks": [{"id": f"t{i}", "pickup": "P1", "delivery": "D", "due": 60.0, "release": 1.5}
                     for i in range(200_000)]}
    text = json.dumps(doc)
    load_before = open("/proc/loadavg").read().split()[:3]
    rows = [("former character loop", *best_of(loop_depth, text)),
            ("jsonio._max_depth (numpy)", *best_of(jsonio._max_depth, text)),
            ("json.loads (no guards)", best_of(json.loads, text)[0], "-"),
            ("jsonio.load_json_text (all guards)", best_of(lambda t: jsonio.load_json_text(t, "x"), text)[0], "-")]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    out = [f"# JSON guard timings on a {len(text) / 1e6:.1f} MB text (200,000 tasks)", "",
           f"- command: `python benchmarks/json-guard/depth_scan.py`; "
           f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, "
           f"commit {commit}, load average {' '.join(load_before)} before, "
           f"{' '.join(open('/proc/loadavg').read().split()[:3])} after, {os.cpu_count()} cores (shared)",
           "- best of 3 runs each", "", "| what | seconds | depth |", "| --- | --- | --- |"]
    out += [f"| {name} | {secs:.3f} | {depth} |" for name, secs, depth in rows]
    path = Path(__file__).with_name("results.md")
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    print(path.read_text())


if __name__ == "__main__":
    main()
