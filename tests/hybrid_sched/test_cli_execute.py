"""`hybrid-sched execute INSTANCE SOLUTION`: task orders in, the solution with timed paths and executed figures out."""

from __future__ import annotations

import json

import pytest

from hybrid_sched.cli import main
from hybrid_sched.instance import load_instance
from hybrid_sched.solution import check_solution
from hybrid_sched.timed import Stay, find_conflicts


def _orders(doc: dict) -> list[list[str]]:
    return [[e["task"] for e in r["tasks"]] for r in doc["routes"]]


@pytest.fixture
def plain(crafted_conflict, tmp_path):
    """The crafted solution's orders with every timed path and figure taken out (what a file from elsewhere
    may hold: orders only)."""
    doc = json.loads(crafted_conflict.solution_path.read_text())
    for r in doc["routes"]:
        del r["timed_path"]
    path = tmp_path / "orders.json"
    path.write_text(json.dumps(doc))
    return path


def test_execute_writes_collision_free_timed_paths(crafted_conflict, plain, tmp_path, capsys):
    """The orders of a conflicting file come back collision-free: the same orders, a timed path per route,
    zero conflicts by the checker, and `evaluate` finds the file consistent and valid."""
    out = tmp_path / "executed.json"
    capsys.readouterr()
    assert main(["execute", str(crafted_conflict.instance_path), str(plain), "--output", str(out)]) == 0
    err = capsys.readouterr().err
    assert "executed, feasible" in err and "conflicts 0" in err
    doc = json.loads(out.read_text())
    assert doc["status"] == "feasible" and _orders(doc) == _orders(crafted_conflict.doc)
    assert all(r["timed_path"] for r in doc["routes"])
    assert doc["metrics"]["conflicts"] == 0 and doc["metrics"]["execution_delay"] >= 0
    assert doc["stats"]["executed_from"]["status"] == "unknown"
    ci = crafted_conflict.ci
    paths = [[Stay(n, a, d) for n, a, d in r["timed_path"]] for r in doc["routes"]]
    assert find_conflicts(ci, paths) == []
    check = check_solution(ci, doc, str(out))
    assert check.problems == () and check.evaluation.is_valid
    capsys.readouterr()
    assert main(["evaluate", str(crafted_conflict.instance_path), str(out)]) == 0


def test_execute_prints_json_on_stdout_without_output(crafted_conflict, plain, capsys):
    """Without --output the executed solution is the JSON on stdout, the summary line on stderr."""
    capsys.readouterr()
    assert main(["execute", str(crafted_conflict.instance_path), str(plain)]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["format"] == "hybrid-sched/solution@1" and len(doc["routes"]) == 4
    assert len(cap.err.strip().splitlines()) == 1


def test_unresolved_conflicts_exit_4_with_the_file_written(crafted_conflict, plain, tmp_path, monkeypatch, capsys):
    """When the executor leaves conflicts (here: it returns the crafted conflicting paths), the solution is
    written with status unknown and its conflict violations, and the command exits 4."""
    import hybrid_sched.execute as execute_module
    from hybrid_sched.timed import Execution, TaskTimes

    doc = crafted_conflict.doc
    paths = [[Stay(n, a, d) for n, a, d in r["timed_path"]] for r in doc["routes"]]
    conflicting = Execution(paths, {0: TaskTimes(1, 2, 5, 6), 1: TaskTimes(1, 2, 5, 6)},
                            find_conflicts(crafted_conflict.ci, paths), {"runtime_s": 0.0})
    monkeypatch.setattr(execute_module, "execute", lambda ci, routes, deadline=None, seed=0: conflicting)
    out = tmp_path / "executed.json"
    assert main(["execute", str(crafted_conflict.instance_path), str(plain), "-o", str(out)]) == 4
    written = json.loads(out.read_text())
    assert written["status"] == "unknown" and written["metrics"]["conflicts"] == 2
    assert sorted(v["kind"] for v in written["violations"] if v["constraint"] == "conflict") == ["head-on", "node"]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_conflicts_off_is_refused(crafted_conflict, plain, tmp_path, capsys):
    """An instance with conflicts 'off' has nothing to execute: exit 2 naming the file and constraints.conflicts."""
    data = json.loads(crafted_conflict.instance_path.read_text())
    data["constraints"]["conflicts"] = "off"
    off = tmp_path / "off.json"
    off.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["execute", str(off), str(plain)]) == 2
    err = _one_line_error(capsys)
    assert "off.json" in err and "constraints.conflicts" in err


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["routes"][0]["tasks"][0].update(task="t9"), "routes[0].tasks[0].task"),
    (lambda d: d.update(instance="another"), "instance"),
    (lambda d: d["routes"].pop(), "routes"),
    (lambda d: d["routes"][1]["tasks"].append(dict(d["routes"][0]["tasks"][0])), "routes[1].tasks[1].task"),
])
def test_bad_solution_files_exit_2_naming_file_and_field(crafted_conflict, plain, tmp_path, capsys, edit, field):
    """Unknown task, another instance, a missing AGV, a task served twice: one line, file and field named."""
    doc = json.loads(plain.read_text())
    edit(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["execute", str(crafted_conflict.instance_path), str(bad)]) == 2
    err = _one_line_error(capsys)
    assert "bad.json" in err and field in err


def test_unwritable_output_is_refused_before_any_work(crafted_conflict, plain, tmp_path, capsys):
    """--output in a missing folder: exit 2 naming --output."""
    capsys.readouterr()
    assert main(["execute", str(crafted_conflict.instance_path), str(plain), "-o",
                 str(tmp_path / "missing" / "x.json")]) == 2
    assert "--output" in _one_line_error(capsys)


def test_execute_on_a_generated_warehouse_matches_the_solve_path(tmp_path):
    """On a generated warehouse grid, executing the rule orders gives the figures build_solution gives when the
    rule solver solves the conflict-aware instance itself (the same executor behind both)."""
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.generate import GeneratorConfig, generate_instance
    from hybrid_sched.instance import parse_instance
    from hybrid_sched.solution import solution_to_dict
    from solvers import Budget, get_solver

    data = generate_instance(GeneratorConfig(map="warehouse", num_tasks=12, num_agvs=5, num_depots=5, rows=12,
                                             cols=16, seed=4))
    data["constraints"]["conflicts"] = "avoid"
    path = tmp_path / "wh.json"
    path.write_text(json.dumps(data))
    ci = compile_instance(parse_instance(data))
    sol = get_solver("rule").solve(ci, Budget(time_limit_s=10.0), seed=0)
    solved = json.loads(json.dumps(solution_to_dict(ci, sol)))
    src = tmp_path / "rule.json"
    src.write_text(json.dumps(solved))
    out = tmp_path / "executed.json"
    assert main(["execute", str(path), str(src), "-o", str(out)]) == 0
    executed = json.loads(out.read_text())
    assert _orders(executed) == _orders(solved)
    assert executed["metrics"] == pytest.approx(solved["metrics"])
    assert check_solution(load_instance(path), executed).problems == ()
