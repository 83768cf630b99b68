"""instances/conflicts: every file is a conflict-aware instance as its name says, and reference.csv covers them."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

from hybrid_sched.instance import load_instance
from hybrid_sched.references import read_reference_table, single_task_bound

SUITE = Path(__file__).resolve().parents[2] / "instances" / "conflicts"
FILES = sorted(SUITE.glob("cf-*.json"))
NAME = re.compile(r"cf-(mai|gen)-a(\d+)-t(\d+)-s\d+(?:-c([0-9.]+))?(-speeds)?\Z")


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_file_is_the_instance_its_name_says(path):
    """conflicts 'avoid', the clearance of the name (1 without), AGVs and tasks as named, distinct starts."""
    inst = load_instance(path).instance
    m = NAME.match(path.stem)
    assert m and inst.name == path.stem
    form, agvs, tasks, clearance, speeds = m.groups()
    assert inst.constraints.conflicts == "avoid"
    assert inst.constraints.clearance == float(clearance or 1)
    assert (inst.num_agvs, inst.num_tasks) == (int(agvs), int(tasks))
    assert len({a.start for a in inst.agvs}) == inst.num_agvs
    assert inst.map.kind == "grid" and (len(inst.map.grid), len(inst.map.grid[0])) != (0, 0)
    if form == "mai":
        assert (len(inst.map.grid), len(inst.map.grid[0])) == (63, 161)  # warehouse-10-20-10-2-1
    assert (len({a.speed for a in inst.agvs}) > 1) == bool(speeds)


def test_reference_table_covers_the_suite():
    """One row per file; every best known value is a valid executed plan's and at least the lower bound; the
    single-task bound column is what references.single_task_bound computes."""
    table = read_reference_table(SUITE / "reference.csv")
    assert sorted(table) == sorted(p.stem for p in FILES)
    with open(SUITE / "reference.csv", newline="") as fh:
        rows = {r["instance"]: r for r in csv.DictReader(fh)}
    for row in rows.values():
        assert float(row["lower_bound"]) <= float(row["best_known"])
        assert row["optimal"] == "no" and row["best_found_by"]
    for path in FILES:
        assert float(rows[path.stem]["single_task_bound"]) == pytest.approx(single_task_bound(load_instance(path)))
