"""Bench output folders compared: up to timing (``A B``), or one candidate solver against the others.

``python -m hybrid_sched.bench.compare A B``

The same sweep run twice (two backends, or an interrupted-then-resumed run
and an uninterrupted one) of deterministic solvers gives the same cells and
the same summary apart from the fields that measure time. This module says
which fields those are and lists every other difference: the set of cell
keys, each record field by field, and ``summary.csv``, ``pairwise.csv`` and
``instances.csv`` row by row. Exit 0 when there is none, 1 otherwise. The
top level imports only the standard library.

``python -m hybrid_sched.bench.compare --candidate NAME DIR... [--reference CSV]...``
reads the records of every ``DIR/results.jsonl`` and writes a markdown table
of :func:`hybrid_sched.bench.summary.candidate_comparison`: per suite, time
limit and other solver, the candidate's wins, ties and losses, its win share,
the geometric mean of its objective ratios and the Wilcoxon p-value
(definitions: the docstring of :mod:`hybrid_sched.bench.summary`).
``--reference`` tables give proven optima
(:func:`hybrid_sched.references.read_reference_table`) and lower bounds (their
``lower_bound`` or ``bound`` column). The ``meets`` column says whether the
row reaches ``--max-ratio`` (default 0.97), ``--min-win-share`` (0.8) and
``p < --alpha`` (0.05); with ``--check`` the exit code is 1 when a row does
not. Bad input: one line, exit 2.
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


LOWER_BOUND_COLUMNS = ("lower_bound", "bound", "solver_bound")
"""Columns a ``--reference`` table may give a proven lower bound in (the first present is read)."""


def read_lower_bounds(path: str | Path) -> dict[str, float]:
    """Instance -> proven lower bound of a table (empty when it has none of :data:`LOWER_BOUND_COLUMNS`).

    Raises
    ------
    InputError
        When the file cannot be read or a bound is not a finite number (naming the row and the column).
    """
    import math

    from hybrid_sched.errors import InputError

    source = str(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.DictReader([ln for ln in fh if not ln.startswith("#")])
            rows = list(reader)
            fields = [(f or "").strip() for f in (reader.fieldnames or [])]
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source) from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise InputError(f"bad CSV: {exc}", source) from None
    col = next((c for c in LOWER_BOUND_COLUMNS if c in fields), None)
    out: dict[str, float] = {}
    if col is None:
        return out
    for n, raw in enumerate(rows, 2):
        row = {(k or "").strip(): v for k, v in raw.items()}
        text = (row.get(col) or "").strip()
        if text.lower() in ("", "none", "null", "n/a", "na", "-"):
            continue
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"row {n}, {col}: expected a number, got {text!r}", source) from None
        if not math.isfinite(value):
            raise InputError(f"row {n}, {col}: must be finite, got {text!r}", source)
        out[(row.get("instance") or "").strip()] = value
    return out


def meets(row: dict[str, Any], max_ratio: float, min_win_share: float, alpha: float) -> str:
    """``yes`` when the row reaches all three targets, else ``no`` and the ones it misses (ratio, wins, p)."""
    missed = []
    if row["geomean_ratio"] is None or row["geomean_ratio"] > max_ratio:
        missed.append("ratio")
    if row["win_share"] is None or row["win_share"] < min_win_share:
        missed.append("wins")
    if row["wilcoxon_p"] is None or row["wilcoxon_p"] >= alpha:
        missed.append("p")
    return "yes" if not missed else "no (" + ", ".join(missed) + ")"


def _cell(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def candidate_markdown(rows: Sequence[dict[str, Any]], max_ratio: float, min_win_share: float, alpha: float,
                       sources: Sequence[str]) -> str:
    """The markdown table of candidate-comparison rows, with a ``meets`` column for the three targets."""
    from hybrid_sched.bench.summary import VERSUS_COLUMNS

    cols = VERSUS_COLUMNS + ("meets",)
    lines = [f"Candidate comparison of {', '.join(f'`{s}`' for s in sources)} (definitions: "
             f"`hybrid_sched/bench/summary.py`). `meets`: geomean_ratio <= {max_ratio:g}, "
             f"win_share >= {min_win_share:g} and wilcoxon_p < {alpha:g}.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [_cell(r[c]) for c in VERSUS_COLUMNS] + [meets(r, max_ratio, min_win_share, alpha)]
        lines.append("| " + " | ".join(cells) + " |")
    if not rows:
        lines.append("(no other solver shares a suite and time limit with the candidate)")
    return "\n".join(lines) + "\n"


def _candidate_main(args) -> int:
    from hybrid_sched.bench.summary import candidate_comparison, merge_references, read_reference
    from hybrid_sched.errors import InputError, error_line

    try:
        records: dict[str, dict[str, Any]] = {}
        for d in args.dirs:
            path = Path(d) / RESULTS_FILE
            if not path.is_file():
                raise InputError(f"no {RESULTS_FILE} in this folder", d)
            for rec in read_results(path):
                if rec["key"] in records:
                    raise InputError(f"cell {rec['key']} is also in another folder given", d)
                records[rec["key"]] = rec
        if not any(r["solver"] == args.candidate for r in records.values()):
            raise InputError(f"--candidate: no record of solver {args.candidate!r}", args.dirs[0])
        reference = merge_references(read_reference(p) for p in args.reference)
        bounds: dict[str, float] = {}
        for p in args.reference:
            for name, b in read_lower_bounds(p).items():
                bounds[name] = max(b, bounds.get(name, b))
    except InputError as exc:
        print(error_line(exc.message, exc.source), file=sys.stderr)
        return 2
    rows = candidate_comparison(list(records.values()), args.candidate, reference, bounds)
    text = candidate_markdown(rows, args.max_ratio, args.min_win_share, args.alpha, args.dirs)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    missed = [r for r in rows if meets(r, args.max_ratio, args.min_win_share, args.alpha) != "yes"]
    return 1 if args.check and (missed or not rows) else 0


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m hybrid_sched.bench.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", metavar="DIR",
                   help="bench output folders: two to compare up to timing, or one or more with --candidate")
    p.add_argument("--candidate", metavar="SOLVER", help="compare this solver against every other one")
    p.add_argument("--reference", action="append", default=[], metavar="CSV",
                   help="a table of proven optima and lower bounds (repeatable; with --candidate)")
    p.add_argument("--max-ratio", type=float, default=0.97, help="target geometric-mean ratio (default 0.97)")
    p.add_argument("--min-win-share", type=float, default=0.8, help="target share of wins (default 0.8)")
    p.add_argument("--alpha", type=float, default=0.05, help="the Wilcoxon p-value must be below it (default 0.05)")
    p.add_argument("--out", metavar="FILE.md", help="write the markdown table here instead of stdout")
    p.add_argument("--check", action="store_true", help="exit 1 when a row misses a target")
    args = p.parse_args(argv)
    if args.candidate is not None:
        return _candidate_main(args)
    if len(args.dirs) != 2:
        p.error("give two folders, or --candidate SOLVER and one or more")
    args.a, args.b = args.dirs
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
