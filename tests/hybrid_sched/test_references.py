"""The reference-table builder on synthetic results files."""

from __future__ import annotations

import csv
import glob
import json
from pathlib import Path

import pytest

from hybrid_sched.errors import InputError
from hybrid_sched.instance import load_instance
from hybrid_sched.references import (
    Reference,
    main,
    read_optima,
    read_records,
    read_reference_table,
    reference_rows,
    single_task_bound,
)

INSTANCE = {"format": "hybrid-sched/instance@1", "name": "{name}", "map": {"grid": ["..."]},
            "agvs": [{"id": "a", "start": "r0c0"}],
            "tasks": [{"id": "t1", "pickup": "r0c1", "delivery": "r0c2"},
                      {"id": "t2", "pickup": "r0c2", "delivery": "r0c0"}]}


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
    assert float(i1["solver_bound"]) == 55.0 and i1["solver_bound_by"] == "mip@60s"
    assert i1["solver_bound_source"] == "b/deep/results.jsonl" and i1["lower_bound_by"] == "mip@60s"
    assert float(i1["gap_pct"]) == pytest.approx(45.0) and i1["optimal"] == "no" and i1["records"] == 5
    i2 = rows["i2"]
    assert float(i2["best_known"]) == 50.0 and i2["best_found_by"] == "cpsat@1s" and i2["best_ties"] == 1
    assert float(i2["lower_bound"]) == 50.0 and i2["optimal"] == "yes" and float(i2["gap_pct"]) == 0.0
    i3 = rows["i3"]
    assert i3["best_known"] == "" and i3["best_found_by"] == "no schedule found"
    assert i3["lower_bound"] == "" and i3["solver_bound_by"] == "none proven" and i3["optimal"] == "no"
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
    assert "3 instances, 2 with a solver's lower bound, 1 proven optimal" in capsys.readouterr().err
    with open(out, newline="") as fh:
        assert [r["instance"] for r in csv.DictReader(fh)] == ["i1", "i2", "i3"]
    ref = read_reference_table(out)  # the table doubles as a --reference file of the bench
    assert ref["i1"].best_known == 100.0 and ref["i1"].optimal is None
    assert ref["i2"].optimal == 50.0 and ref["i3"].best_known is None
    with open(out, newline="") as fh:
        i3 = next(r for r in csv.DictReader(fh) if r["instance"] == "i3")
    assert float(i3["single_task_bound"]) == 4.0 and i3["lower_bound_by"] == "single-task bound"


def test_single_task_bound_by_hand_and_where_it_decides(layout):
    suite, results = layout
    # Grid "...", AGV at r0c0: t1 r0c1 -> r0c2 completes at 2 alone, t2 r0c2 -> r0c0 at 2 + 2 = 4.
    assert single_task_bound(load_instance(str(suite / "i1.json"))) == 4.0
    rows = {r["instance"]: r for r in reference_rows(read_records(results), suite,
                                                      single_task={"i1": 4.0, "i2": 50.0, "i3": 4.0})}
    assert rows["i1"]["lower_bound_by"] == "mip@60s"  # the solver's 55 beats 4
    assert rows["i2"]["optimal"] == "yes"
    rows = {r["instance"]: r for r in reference_rows(read_records(results), suite, single_task={"i1": 100.0})}
    assert rows["i1"]["lower_bound_by"] == "single-task bound" and rows["i1"]["optimal"] == "yes"


ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(glob.glob(str(ROOT / "tests" / "data" / "spec_examples" / "*.expected.json")))


def test_single_task_bound_never_exceeds_a_known_optimum():
    assert EXAMPLES, "tests/data/spec_examples holds the spec's examples"
    checked = 0
    for exp in EXAMPLES:
        with open(exp) as fh:
            opt = json.load(fh).get("optimal_objective")
        if not isinstance(opt, (int, float)):
            continue
        bound = single_task_bound(load_instance(exp.replace(".expected.json", ".json")))
        assert 0 < bound <= opt * (1 + 1e-9), exp
        checked += 1
    assert checked >= 10


def test_bad_inputs(layout, tmp_path, capsys):
    suite, results = layout
    with pytest.raises(InputError, match="no results.jsonl"):
        read_records(suite)
    (results / "a" / "results.jsonl").write_text('{"suite": "mysuite"}\nnot json\n')
    with pytest.raises(InputError, match="line 2: not a JSON record"):
        read_records(results)
    assert main([str(results), "--suite", str(suite)]) == 2
    assert "line 2" in capsys.readouterr().err


# -- the one reader of reference tables ------------------------------------------------------------

def test_reader_column_spellings(tmp_path):
    """optima.csv (optimal_objective + status), reference.csv (best_known + optimal flag), comments."""
    f = tmp_path / "optima.csv"
    f.write_text("# made by hand\ninstance,num_tasks,status,optimal_objective,command\n"
                 "a,3,optimal,71.0,x\nb,2,infeasible,,y\nc,4,feasible,80.5,z\n")
    assert read_reference_table(f) == {"a": Reference(71.0, 71.0), "b": Reference(None, None, infeasible=True),
                                       "c": Reference(80.5, None)}  # c: a value without a proof
    assert read_optima(f) == {"a": 71.0}
    f.write_text("instance,best_known,optimal\na,10,yes\nb,12,no\nc,7,6.5\nd,,\n")
    assert read_reference_table(str(f)) == {"a": Reference(10.0, 10.0), "b": Reference(12.0, None),
                                            "c": Reference(7.0, 6.5), "d": Reference()}
    f.write_text("")
    assert read_reference_table(f) == {}


@pytest.mark.parametrize("text, message", [
    ("name,value\na,1\n", "needs columns instance"),
    ("instance,best_known\na,fast\n", "row 2, best_known: expected a number"),
    ("instance,best_known\na,1\nb,inf\n", "row 3, best_known: must be finite"),
    ("instance,optimal_objective\na,1\na,2\n", "row 3, instance: 'a' given twice"),
    ("instance,best_known\n,1\n", "row 2, instance: empty"),
])
def test_reader_names_the_file_row_and_column(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        read_reference_table(f)
    assert str(err.value).startswith(str(f))
    with pytest.raises(InputError, match="cannot read"):
        read_reference_table(tmp_path / "missing.csv")


def test_every_shipped_table_reads():
    """The suites' optima.csv and reference.csv files, through the one reader."""
    tiny = read_reference_table(ROOT / "instances" / "tiny" / "optima.csv")
    assert len(tiny) == 24 and sum(r.optimal is not None for r in tiny.values()) == 22
    assert sorted(n for n, r in tiny.items() if r.infeasible) == ["tiny-23-wh-t2a3-infeasible-balance",
                                                                   "tiny-24-graph-t4a2-infeasible-due"]
    assert len(read_optima(ROOT / "instances" / "small" / "optima.csv")) == 22
    for suite in ("medium", "large", "warehouse"):
        path = ROOT / "instances" / suite / "reference.csv"
        table = read_reference_table(path)
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert sorted(table) == sorted(r["instance"] for r in rows)
        for r in rows:
            assert (table[r["instance"]].optimal is not None) == (r["optimal"] == "yes"), (suite, r["instance"])


@pytest.mark.parametrize("suite", ["medium", "large", "warehouse", "conflicts", "test/t50", "test/t200", "test/t1000"])
def test_shipped_reference_tables_match_the_committed_runs(suite):
    """Each reference.csv is what ``python -m hybrid_sched.references benchmarks --suite ...`` builds now.

    Compares every column a solver record decides (the single-task bound needs the instances compiled and is
    held by the tests above), so a run added to benchmarks/ without a rebuild, or a value no committed run
    holds, fails here.
    """
    rows = reference_rows(read_records(ROOT / "benchmarks"), ROOT / "instances" / suite, relative_to=ROOT)
    with open(ROOT / "instances" / suite / "reference.csv", newline="") as fh:
        shipped = {r["instance"]: r for r in csv.DictReader(fh)}
    assert sorted(shipped) == sorted(r["instance"] for r in rows)
    for r in rows:
        s = shipped[r["instance"]]
        for col in ("best_known", "best_found_by", "best_ties", "best_source", "solver_bound", "solver_bound_by",
                    "solver_bound_source", "records"):
            assert str(r[col]) == s[col], (suite, r["instance"], col)
        assert s["single_task_bound"] != "" and float(s["lower_bound"]) >= float(s["single_task_bound"])
