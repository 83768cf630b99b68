"""Print the figures of docs/results.md "Held-out test suites" from this folder's runs.

The default ``hybrid`` (no policy) ran as ``hybrid-nopolicy`` in t50, t200 and t1000-60s, where ``hybrid`` was
today's ``hybrid-policy`` (the policy's greedy start at <= 0.1 s per task): its comparisons are each folder's
``compare-default.md`` (``--candidate hybrid-nopolicy``). In t200-60s (0.3 s per task) that ``hybrid`` took no
policy, so it is the default there (``compare-hybrid.md``).

    python benchmarks/heldout-final2/analyze.py

Gaps are ``(F - F*) / |F*|`` against ``instances/test/small/optima.csv``; a plan that breaks a hard constraint is
counted apart (the readers are ``benchmarks/heldout-final/analyze.py``'s, given this folder).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("heldout_final_analyze", HERE.parent / "heldout-final" / "analyze.py")
_readers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_readers)


def small(run: str) -> None:
    _readers.small(run, HERE)


def comparisons(run: str, name: str = "compare-hybrid.md") -> None:
    _readers.comparisons(run, HERE, name)


if __name__ == "__main__":
    small("small-2s")
    small("small-2s-busy")
    print("# the default (hybrid-nopolicy in t50, t200, t1000-60s; hybrid in t200-60s)")
    for run in ("t50", "t200", "t1000-60s"):
        comparisons(run, "compare-default.md")
    comparisons("t200-60s")
    print("# the policy's start (then named hybrid, now hybrid-policy) against the default, and ablation-t50")
    for run in ("t50", "t200", "t1000-60s", "ablation-t50"):
        comparisons(run)
