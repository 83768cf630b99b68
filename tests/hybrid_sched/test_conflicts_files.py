"""The files of conflicts.md: the instance keys and their rules, timed paths in solutions, the schemas.

Every malformed file of ``tests/data/conflicts/malformed/`` is refused by
``hybrid-sched validate`` with exit 2 and one line naming the field listed in
its ``expected.csv``; ``conflicts: "off"`` (the default) leaves files exactly
as they were (no new keys written, no new metrics).
"""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path

import jsonschema
import pytest

from hybrid_sched import cli, schema
from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import instance_to_dict, load_instance, parse_instance
from hybrid_sched.model import Constraints, field_default
from hybrid_sched.solution import build_solution, check_solution, solution_to_dict
from hybrid_sched.timed import Execution, Stay, TaskTimes

DATA = Path(__file__).resolve().parents[1] / "data" / "conflicts"
MALFORMED = DATA / "malformed"
EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))


def _expected() -> dict[str, str]:
    with (MALFORMED / "expected.csv").open(newline="", encoding="utf-8") as fh:
        return {row["file"]: row["message_contains"] for row in csv.DictReader(fh)}


EXPECTED = _expected()
GRID = {
    "format": "hybrid-sched/instance@1", "name": "g", "map": {"grid": ["...", "..."]},
    "agvs": [{"id": "A", "start": "r0c0"}, {"id": "B", "start": "r0c2"}],
    "tasks": [{"id": "t1", "pickup": "r0c1", "delivery": "r1c1"}],
}


def test_every_malformed_file_is_listed():
    """The corpus and expected.csv name the same files."""
    assert sorted(EXPECTED) == sorted(p.name for p in MALFORMED.glob("*.json"))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_malformed_conflict_instance_is_refused_naming_the_field(capsys, name):
    """validate: exit 2, one line on stderr naming the file and the field, no traceback."""
    path = MALFORMED / name
    rc = cli.main(["validate", str(path)])
    lines = capsys.readouterr().err.splitlines()
    assert rc == 2
    assert len(lines) == 1, lines
    assert name in lines[0] and EXPECTED[name] in lines[0], lines[0]


def test_defaults_come_from_the_model():
    """Omitted keys mean conflicts 'off' and clearance 1, read from model.Constraints."""
    inst = parse_instance(GRID)
    assert inst.constraints.conflicts == field_default(Constraints, "conflicts") == "off"
    assert inst.constraints.clearance == field_default(Constraints, "clearance") == 1.0


def test_shared_start_and_euclidean_map_are_fine_without_conflicts():
    """The two rules of conflicts.md section 1 apply only with 'avoid'."""
    doc = copy.deepcopy(GRID)
    doc["agvs"][1]["start"] = "r0c0"
    parse_instance(doc)
    doc["constraints"] = {"conflicts": "avoid"}
    with pytest.raises(ValueError, match=r"agvs\[1\] \(B\)\.start"):
        parse_instance(doc)


def test_avoid_instance_round_trips():
    """parse(to_dict(x)) == x with conflicts and clearance set."""
    doc = copy.deepcopy(GRID)
    doc["constraints"] = {"conflicts": "avoid", "clearance": 2.5}
    inst = parse_instance(doc)
    out = instance_to_dict(inst)
    assert out["constraints"]["conflicts"] == "avoid" and out["constraints"]["clearance"] == 2.5
    assert parse_instance(out) == inst


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.name)
def test_off_instances_write_no_new_keys(path):
    """conflicts 'off': instance_to_dict writes what it wrote before the keys existed; a clearance alone is kept."""
    inst = load_instance(path).instance
    out = instance_to_dict(inst)
    assert "conflicts" not in out["constraints"] and "clearance" not in out["constraints"]
    doc = copy.deepcopy(out)
    doc["constraints"]["clearance"] = 3.0
    again = instance_to_dict(parse_instance(doc))
    assert again["constraints"]["clearance"] == 3.0 and "conflicts" not in again["constraints"]


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.name)
def test_off_solutions_carry_no_timed_path_or_conflict_metric(path):
    """With conflicts 'off' a solution file has exactly the keys of problem.md section 5."""
    ci = load_instance(path)
    sol = build_solution(ci, "hand", [tuple(range(ci.num_tasks))] + [()] * (ci.num_agvs - 1), None)
    doc = solution_to_dict(ci, sol)
    assert list(doc["metrics"]) == list(schema.METRIC_NAMES)
    assert all(set(r) == {"agv", "tasks"} for r in doc["routes"])
    assert all(set(v) == {"constraint", "amount", "task", "agv"} for v in doc["violations"])


def _cross():
    return load_instance(DATA / "cross.instance.json")


def _free_execution() -> Execution:
    return Execution(
        [[Stay("r1c0", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r1c2", 2.0, None)],
         [Stay("r0c1", 0.0, 1.0), Stay("r1c1", 2.0, 2.0), Stay("r2c1", 3.0, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(2.0, 2.0, 3.0, 3.0)},
    )


def test_timed_path_written_per_route_and_per_task_path_left_out():
    """An executed plan's file: timed_path [[node, arrive, depart|null], ...] per route, no per-task path."""
    ci = _cross()
    doc = solution_to_dict(ci, build_solution(ci, "hand", [(0,), (1,)], None, execution=_free_execution()))
    assert doc["routes"][1]["timed_path"] == [["r0c1", 0.0, 1.0], ["r1c1", 2.0, 2.0], ["r2c1", 3.0, None]]
    assert all("path" not in t for r in doc["routes"] for t in r["tasks"])
    assert doc["metrics"]["conflicts"] == 0 and doc["metrics"]["execution_delay"] == 1.0
    assert doc == json.loads((DATA / "cross-free.solution.json").read_text()) | {"solver": "hand"}


def test_solution_files_match_the_published_schema():
    """Every hand-made solution file, and one written by solution_to_dict, validates against solution.schema.json."""
    sol_schema = json.loads((schema.SCHEMA_DIR / "solution.schema.json").read_text())
    inst_schema = json.loads((schema.SCHEMA_DIR / "instance.schema.json").read_text())
    for p in sorted(DATA.glob("*.solution.json")):
        jsonschema.validate(json.loads(p.read_text()), sol_schema)
    for p in sorted(DATA.glob("*.instance.json")):
        jsonschema.validate(json.loads(p.read_text()), inst_schema)
    bad = json.loads((DATA / "cross-free.solution.json").read_text())
    bad["routes"][0]["timed_path"][0] = ["r1c0", 0.0]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, sol_schema)


def test_timed_path_stays_are_strict():
    """A stay with a string time or two entries is a malformed file naming routes[i].timed_path."""
    ci = _cross()
    doc = json.loads((DATA / "cross-free.solution.json").read_text())
    for stay in (["r1c0", "0", 0.0], ["r1c0", 0.0], ["", 0.0, 0.0]):
        bad = copy.deepcopy(doc)
        bad["routes"][0]["timed_path"][0] = stay
        with pytest.raises(ValueError, match=r"routes\[0\] \(A\)\.timed_path\[0\]"):
            check_solution(ci, bad)


def test_missing_timed_path_under_avoid_and_given_under_off_are_problems():
    """'avoid' needs every route's timed path; 'off' has none to give (it would silently do nothing)."""
    ci = _cross()
    doc = json.loads((DATA / "cross-free.solution.json").read_text())
    del doc["routes"][1]["timed_path"]
    check = check_solution(ci, doc)
    assert any("routes[1] (B).timed_path: missing" in p for p in check.problems)
    assert any("status: 'feasible'" in p for p in check.problems)
    off = compile_instance(parse_instance(json.loads((DATA / "cross.instance.json").read_text())
                                          | {"constraints": {}}))
    doc = json.loads((DATA / "cross-free.solution.json").read_text())
    check = check_solution(off, doc)
    assert any("routes[0] (A).timed_path: given, but constraints.conflicts is 'off'" in p for p in check.problems)
    assert any("metrics.conflicts: given" in p for p in check.problems)
