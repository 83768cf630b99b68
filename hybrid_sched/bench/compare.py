"""Two bench output folders compared up to timing: ``python -m hybrid_sched.bench.compare A B``.

The same sweep run twice (two backends, or an interrupted-then-resumed run
and an uninterrupted one) of deterministic solvers gives the same cells and
the same summary apart from the fields that measure time. This module says
which fields those are and lists every other difference: the set of cell
keys, each record field by field, and ``summary.csv``, ``pairwise.csv`` and
``instances.csv`` row by row. Exit 0 when there is none, 1 otherwise. The
top level imports only the standard library.
"""

from __future__ import annotations

import csv
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_sched.bench.results import RESULTS_FILE, read_results
from hybrid_sched.bench.summary import TIMING_COLUMNS

TIMING_FIELDS = ("runtime_s", "wall_s", "import_s", "started_at")
"""Record fields that measure time (or tell when the cell ran)."""


def is_timing_stat(name: str) -> bool:
    """A solver ``stats`` entry that measures time: its name ends in ``_s`` or ``_ms`` or holds ``time``
    (``cp_wall_s``, ``search_s``, ``batch_cost_ms``, ``cp_deterministic_time``); the others are compared."""
    return name.endswith(("_s", "_ms")) or "time" in name


SUMMARY_FILES = ("summary.csv", "pairwise.csv", "instances.csv")


def comparable(rec: dict[str, Any]) -> dict[str, Any]:
    """A record without its timing fields (and without the timing entries of its ``stats``)."""
    out = {k: v for k, v in rec.items() if k not in TIMING_FIELDS}
    if isinstance(out.get("stats"), dict):
        out["stats"] = {k: v for k, v in out["stats"].items() if not is_timing_stat(k)}
    return out


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(fh)]


def differences(a: str | Path, b: str | Path) -> list[str]:
    """Every difference between two bench output folders apart from timing, one line each."""
    a, b = Path(a), Path(b)
    out: list[str] = []
    ra = {r["key"]: r for r in read_results(a / RESULTS_FILE)}
    rb = {r["key"]: r for r in read_results(b / RESULTS_FILE)}
    if not ra or not rb:
        out.append(f"{RESULTS_FILE}: {len(ra)} records in {a}, {len(rb)} in {b}")
    out += [f"cell only in {a}: {k}" for k in sorted(set(ra) - set(rb))]
    out += [f"cell only in {b}: {k}" for k in sorted(set(rb) - set(ra))]
    for key in sorted(set(ra) & set(rb)):
        ca, cb = comparable(ra[key]), comparable(rb[key])
        for field in sorted(set(ca) | set(cb)):
            if ca.get(field) != cb.get(field):
                out.append(f"{key}: {field}: {json.dumps(ca.get(field))[:200]} != {json.dumps(cb.get(field))[:200]}")
    for name in SUMMARY_FILES:
        if not (a / name).is_file() or not (b / name).is_file():
            out.append(f"{name}: missing in {a if not (a / name).is_file() else b}")
            continue
        xa, xb = _csv_rows(a / name), _csv_rows(b / name)
        if len(xa) != len(xb):
            out.append(f"{name}: {len(xa)} rows != {len(xb)} rows")
        for n, (x, y) in enumerate(zip(xa, xb), 2):
            for col in x:
                if x[col] != y.get(col):
                    out.append(f"{name}: row {n}, {col}: {x[col]!r} != {y.get(col)!r}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m hybrid_sched.bench.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("a", help="a bench output folder (results.jsonl, summary.csv, ...)")
    p.add_argument("b", help="the other one")
    args = p.parse_args(argv)
    found = differences(args.a, args.b)
    cells = len(read_results(Path(args.a) / RESULTS_FILE))
    for line in found:
        print(line)
    print(f"{cells} cells; {len(found)} differences apart from timing "
          f"(record fields {', '.join(TIMING_FIELDS)}; stats entries named *_s, *_ms, *time*; "
          f"summary columns {', '.join(TIMING_COLUMNS)})")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
