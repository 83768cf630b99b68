"""Compare the process and Ray runs of each suite (``hybrid_sched.bench.compare``, timing left out).

Run from the repository root after ``run.sh``: ``python benchmarks/ray-vs-process/compare.py``.
Prints every difference apart from the timing fields, per suite, and exits 1 if there is one.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hybrid_sched.bench.compare import main

HERE = Path(__file__).resolve().parent


def run() -> int:
    worst = 0
    for suite in ("tiny", "small"):
        print(f"## {suite}: {suite}-process vs {suite}-ray")
        worst = max(worst, main([str(HERE / f"{suite}-process"), str(HERE / f"{suite}-ray")]))
    return worst


if __name__ == "__main__":
    sys.exit(run())
