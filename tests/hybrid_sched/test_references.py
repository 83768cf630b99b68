"""The reference-table builder on synthetic results files."""

from __future__ import annotations

import csv
import json

import pytest

from hybrid_sched.bench import read_reference
from hybrid_sched.errors import InputError
from hybrid_sched.references import main, read_records, reference_rows

INSTANCE = {"format": "hybrid-sched/instance@1", "name": "{name}", "map": {"grid": ["..."]},
            "agvs": [{"id": "a", "start": "r0c0"}],
            "tasks": [{"id": "t1", "pickup": "r0c1", "delivery": "r0c2"}, {"id": "t2", "pickup": "r0c2", "delivery": "r0c0"}]}


def _rec(inst, solver, t, status, obj=None, bound=None, suite="mysuite"):
    return {"suite": suite, "instance": inst, "instance_file": inst, "solver": solver, "time_limit_s": t,
            "status": status, "objective": obj, "bound": bound}


@pytest.fixture
def layout(tmp_path):
    suite = tmp_path / "mysuite"
    suite.mkdir()
    for name in ("i1", "i2", "i3"):
        (suite / f"{name}.json").write_text(json.dumps(INSTANCE).replace("{name}", name))
    (suite / "i1.expected.json").write_text("{}")  # not an instance: skipped
    results = tmp_path / "results"
    (results / "a").mkdir(parents=True)
    (results / "b" / "deep").mkdir(parents=True)
    a = [_rec("i1", "rule", 1.0, "feasible", 120.0),
         _rec("i1", "cpsat", 10.0, "feasible", 100.0, bound=40.0),
         _rec("i1", "ga", 1.0, "feasible", 100.0),
         _rec("i1", "mip", 10.0, "error", 90.0, bound=95.0),  # failed: neither its schedule nor its bound counts
         _rec("i2", "cpsat", 1.0, "optimal", 50.0, bound=None),
         _rec("i1", "rule", 1.0, "feasible", 10.0, suite="othersuite"),  # another suite's instance of the same name
         ]
    b = [_rec("i1", "mip", 60.0, "feasible", 110.0, bound=55.0),
         _rec("i2", "ga", 10.0, "feasible", 50.0),
         _rec("i3", "rule", 1.0, "unknown", None)]
    (results / "a" / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in a))
    (results / "b" / "deep" / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in b) + "\n")
    return suite, results


def test_best_and_bound_with_their_origin(layout):
    suite, results = layout
    rows = {r["instance"]: r for r in reference_rows(read_records(results), suite, relative_to=results)}
    assert set(rows) == {"i1", "i2", "i3"}
    i1 = rows["i1"]
    assert float(i1["best_known"]) == 100.0
    assert i1["best_found_by"] == "ga@1s" and i1["best_ties"] == 1 and i1["best_source"] == "a/results.jsonl"
    assert float(i1["lower_bound"]) == 55.0 and i1["bound_found_by"] == "mip@60s"
    assert i1["bound_source"] == "b/deep/results.jsonl"
    assert float(i1["gap_pct"]) == pytest.approx(45.0) and i1["optimal"] == "no" and i1["records"] == 5
    i2 = rows["i2"]
    assert float(i2["best_known"]) == 50.0 and i2["best_found_by"] == "cpsat@1s" and i2["best_ties"] == 1
    assert float(i2["lower_bound"]) == 50.0 and i2["optimal"] == "yes" and float(i2["gap_pct"]) == 0.0
    i3 = rows["i3"]
    assert i3["best_known"] == "" and i3["best_found_by"] == "no schedule found"
    assert i3["lower_bound"] == "" and i3["bound_found_by"] == "none proven" and i3["optimal"] == "no"
    assert i3["num_tasks"] == 2 and i3["num_agvs"] == 1


def test_bound_above_best_is_flagged(layout, tmp_path):
    suite, results = layout
    recs = read_records(results) + [("x", _rec("i3", "mip", 1.0, "feasible", 10.0, bound=12.0))]
    row = next(r for r in reference_rows(recs, suite) if r["instance"] == "i3")
    assert "above the best known value" in row["note"]


def test_command_writes_a_bench_reference_table(layout, tmp_path, capsys):
    suite, results = layout
    out = tmp_path / "reference.csv"
    assert main([str(results), "--suite", str(suite), "--out", str(out)]) == 0
    assert "3 instances, 2 with a proven lower bound, 1 proven optimal" in capsys.readouterr().err
    with open(out, newline="") as fh:
        assert [r["instance"] for r in csv.DictReader(fh)] == ["i1", "i2", "i3"]
    ref = read_reference(str(out))  # the table doubles as a --reference file of the bench
    assert ref["i1"].best_known == 100.0 and ref["i1"].optimal is None
    assert ref["i2"].optimal == 50.0 and ref["i3"].best_known is None


def test_bad_inputs(layout, tmp_path, capsys):
    suite, results = layout
    with pytest.raises(InputError, match="no results.jsonl"):
        read_records(suite)
    (results / "a" / "results.jsonl").write_text('{"suite": "mysuite"}\nnot json\n')
    with pytest.raises(InputError, match="line 2: not a JSON record"):
        read_records(results)
    assert main([str(results), "--suite", str(suite)]) == 2
    assert "line 2" in capsys.readouterr().err
