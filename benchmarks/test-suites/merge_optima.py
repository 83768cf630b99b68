"""Merge the CP-SAT table of a small suite with its re-solves and the MIP checks into the suite's optima.csv.

``python benchmarks/test-suites/merge_optima.py CPSAT.csv --resolve RESOLVE.csv --mip MIP.csv [--longer LONG.csv]
--out optima.csv``

- a row of ``--resolve`` (the same ``hybrid-sched solve --solver cpsat`` run
  again on the instance file as committed) replaces the first run's row when
  it proves the same optimum (relative 1e-6), else the first row stays and
  the note says what the re-solve gave;
- a ``--mip`` row (``hybrid-sched solve --solver mip``) of a proven instance
  is checked against it: the note says ``mip agrees`` or names the
  disagreement (and the script exits 1 on a disagreement between two proofs);
- a ``--longer`` row (the same CP-SAT command with a longer limit, run on the
  instances the first run did not prove) replaces the row when it proves
  them; otherwise it is one more run for the rule below;
- an instance that no run proves keeps the best objective of any run
  (status ``feasible``: the reader takes it as best known, not optimal) and
  the best bound of any run, the note naming which run gave each.
"""

from __future__ import annotations

import argparse
import csv
import sys

COLUMNS = ("instance", "num_tasks", "num_agvs", "optimal_objective", "status", "bound", "gap_pct", "wall_s",
           "command", "note")


def _rows(path: str | None) -> dict[str, dict[str, str]]:
    if not path:
        return {}
    with open(path, newline="") as fh:
        return {r["instance"]: r for r in csv.DictReader(fh)}


def _num(text: str) -> float | None:
    return float(text) if text not in ("", None) else None


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * max(1.0, abs(a), abs(b))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("cpsat")
    p.add_argument("--resolve", action="append", default=[])
    p.add_argument("--mip", action="append", default=[])
    p.add_argument("--longer", action="append", default=[])
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    base = _rows(a.cpsat)
    resolve = {k: v for path in a.resolve for k, v in _rows(path).items() if k in base}
    mip = {k: v for path in a.mip for k, v in _rows(path).items() if k in base}
    longer = {k: v for path in a.longer for k, v in _rows(path).items() if k in base}
    out, disagreements = [], 0
    for name, row in base.items():
        row = dict(row)
        notes = []
        again = resolve.get(name)
        if again is not None:
            if row["status"] == again["status"] == "optimal" and _close(_num(row["optimal_objective"]),
                                                                        _num(again["optimal_objective"])):
                row = dict(again)
                notes.append("re-solved on the committed file (same optimum)")
            else:
                notes.append(f"re-solve on the committed file: {again['status']} {again['optimal_objective']} "
                             f"bound {again['bound']}")
        long_row = longer.get(name)
        if long_row is not None and row["status"] != "optimal" and long_row["status"] in ("optimal", "infeasible"):
            row = dict(long_row)
            notes.append("proven by the longer CP-SAT run")
            long_row = None
        m = mip.get(name)
        if row["status"] == "optimal" and m is not None:
            if m["status"] == "optimal" and not _close(_num(m["optimal_objective"]), _num(row["optimal_objective"])):
                disagreements += 1
                notes.append(f"MIP DISAGREES: optimal {m['optimal_objective']}")
            elif m["status"] == "optimal":
                notes.append("mip agrees (optimal)")
            else:
                notes.append(f"mip: {m['status']} {m['optimal_objective']} bound {m['bound']}")
        elif row["status"] != "optimal":
            runs = [("cpsat", row)] + ([("cpsat re-solve", again)] if again else []) + ([("mip", m)] if m else [])
            runs += [("longer cpsat", long_row)] if long_row else []
            objs = [(float(r["optimal_objective"]), who) for who, r in runs if r["optimal_objective"] not in ("", None)]
            bounds = [(float(r["bound"]), who) for who, r in runs if r["bound"] not in ("", None)]
            if objs:
                obj, who = min(objs)
                row["optimal_objective"] = obj
                notes.append(f"not proven; best objective by {who}")
            if bounds:
                bound, bwho = max(bounds)
                row["bound"] = bound
                notes.append(f"best bound by {bwho}")
            if objs and bounds:
                row["gap_pct"] = round(100.0 * (obj - bound) / max(1.0, abs(obj)), 3)
            row["status"] = "feasible" if objs else row["status"]
        row["note"] = "; ".join(notes)
        out.append({c: row.get(c, "") for c in COLUMNS})
    with open(a.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(out)
    proven = sum(r["status"] in ("optimal", "infeasible") for r in out)
    print(f"{a.out}: {proven} of {len(out)} proven; {disagreements} disagreements", file=sys.stderr)
    return 1 if disagreements else 0


if __name__ == "__main__":
    sys.exit(main())
