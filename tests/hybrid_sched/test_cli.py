"""The command line (spec section 6): exit codes, outputs, evaluate, help and usage errors.

Exit codes: 0 a schedule (optimal/feasible), 2 bad input or usage (one line
on stderr, no traceback), 3 proven infeasible, 4 unknown; with 3 and 4 the
solution JSON is still written.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hybrid_sched import cli

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXAMPLE_IDS = sorted(p.name.split(".")[0] for p in EXAMPLES.glob("ex-*.expected.json"))


def _expected(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.expected.json").read_text())


def _run(capsys, *argv: str) -> tuple[int, str, list[str]]:
    rc = cli.main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err.splitlines()


def _solve_to_file(capsys, tmp_path: Path, name: str, solver: str = "brute") -> tuple[Path, Path]:
    inst = EXAMPLES / f"{name}.json"
    sol = tmp_path / f"{name}.{solver}.solution.json"
    rc, out, _err = _run(capsys, "solve", str(inst), "--solver", solver, "--time-limit", "30", "-o", str(sol))
    assert rc == 0 and out == ""
    return inst, sol


@pytest.mark.parametrize("name", EXAMPLE_IDS)
def test_solve_brute_gives_the_expected_optimum(capsys, name):
    """``solve --solver brute`` on every spec example: the optimum, or exit 3 when infeasible."""
    exp = _expected(name)
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / f"{name}.json"), "--solver", "brute",
                        "--time-limit", "60")
    doc = json.loads(out)
    assert len(err) == 1 and "brute" in err[0]
    assert doc["format"] == "hybrid-sched/solution@1" and doc["instance"] == name
    assert [r["agv"] for r in doc["routes"]] == [a["id"] for a in
                                                  json.loads((EXAMPLES / f"{name}.json").read_text())["agvs"]]
    if exp["optimal_objective"] is None:
        assert rc == 3
        assert doc["status"] == "infeasible" and doc["objective"] is None
    else:
        assert rc == 0
        assert doc["status"] == "optimal"
        assert math.isclose(doc["objective"], exp["optimal_objective"], rel_tol=1e-9)
        for metric, value in exp["optimal_metrics"].items():
            got = doc["metrics"][metric]
            assert (got is None and value is None) or math.isclose(got, value, rel_tol=1e-9, abs_tol=1e-9)
        assert doc["violations"] == [] and doc["unassigned"] == []


def test_output_file_instead_of_stdout(capsys, tmp_path):
    """With --output the JSON goes to the file, stdout stays empty, the summary goes to stderr."""
    inst = EXAMPLES / "ex-002-grid.json"
    out_file = tmp_path / "sol.json"
    rc, out, err = _run(capsys, "solve", str(inst), "--solver", "rule", "-o", str(out_file))
    assert rc == 0 and out == ""
    assert len(err) == 1 and err[0].startswith("rule: feasible")
    doc = json.loads(out_file.read_text())
    assert doc["solver"] == "rule" and doc["status"] == "feasible"
    # The same solve to stdout prints the same document (up to the runtime).
    rc, out, _ = _run(capsys, "solve", str(inst), "--solver", "rule")
    stdout_doc = json.loads(out)
    assert rc == 0
    stdout_doc["runtime_s"] = doc["runtime_s"]
    assert stdout_doc == doc


def test_unknown_status_exits_4_and_still_writes_the_solution(capsys, tmp_path):
    """The rule heuristic breaks a hard constraint: status unknown, exit 4, violations written."""
    out_file = tmp_path / "sol.json"
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / "ex-014-infeasible.json"), "--solver", "rule",
                        "-o", str(out_file))
    assert rc == 4
    doc = json.loads(out_file.read_text())
    assert doc["status"] == "unknown"
    assert doc["violations"] and doc["violations"][0]["constraint"] == "balance"
    assert "breaks balance" in err[0]


def test_infeasible_exit_3_with_output_file(capsys, tmp_path):
    """Proven infeasible: exit 3, the file records it (no routes, every task unassigned), evaluate accepts it."""
    out_file = tmp_path / "sol.json"
    rc, _out, _err = _run(capsys, "solve", str(EXAMPLES / "ex-013-hard-deadlines.json"), "--solver", "brute",
                          "-o", str(out_file))
    assert rc == 3
    doc = json.loads(out_file.read_text())
    assert doc["status"] == "infeasible"
    tasks = json.loads((EXAMPLES / "ex-013-hard-deadlines.json").read_text())["tasks"]
    assert sorted(doc["unassigned"]) == sorted(t["id"] for t in tasks)
    # The no-schedule file is consistent for ``evaluate`` (exit 0, reported as not valid) ...
    inst = EXAMPLES / "ex-013-hard-deadlines.json"
    rc, out, err = _run(capsys, "evaluate", str(inst), str(out_file))
    assert rc == 0, err
    report = json.loads(out)
    assert report["consistent"] and not report["valid"]
    # ... but not once it claims an objective or violations it cannot have.
    for key, value in (("objective", 12.0), ("violations", [{"constraint": "deadline", "amount": 1.0,
                                                             "task": "t0", "agv": None}])):
        tampered = dict(doc, **{key: value})
        out_file.write_text(json.dumps(tampered))
        rc, _out, err = _run(capsys, "evaluate", str(inst), str(out_file))
        assert rc == 2 and len(err) == 1 and f"{key}:" in err[0] and "no schedule" in err[0]


def test_validate_exit_codes(capsys):
    """validate: 0 for a good file, 2 with one line for a bad one."""
    rc, _out, err = _run(capsys, "validate", str(EXAMPLES / "ex-000-grid.json"))
    assert rc == 0 and "ok" in err[0]
    bad = Path(__file__).resolve().parents[1] / "data" / "malformed" / "zero-speed.json"
    rc, _out, err = _run(capsys, "validate", str(bad))
    assert rc == 2 and len(err) == 1 and str(bad) in err[0] and "speed" in err[0]


def test_solve_bad_instance_exits_2(capsys):
    """solve on a malformed file: exit 2, one line naming file and field, nothing on stdout."""
    bad = Path(__file__).resolve().parents[1] / "data" / "malformed" / "due-before-release.json"
    rc, out, err = _run(capsys, "solve", str(bad), "--solver", "rule")
    assert rc == 2 and out == ""
    assert len(err) == 1 and str(bad) in err[0] and "due" in err[0]


@pytest.mark.parametrize("name", ["ex-000-grid", "ex-007-euclid", "ex-008-graph"])
def test_evaluate_accepts_a_solution_written_by_solve(capsys, tmp_path, name):
    """A solution written by solve is consistent with the evaluator (exit 0, report on stdout)."""
    inst, sol = _solve_to_file(capsys, tmp_path, name)
    rc, out, err = _run(capsys, "evaluate", str(inst), str(sol))
    report = json.loads(out)
    assert rc == 0
    assert report["consistent"] and report["valid"] and report["problems"] == []
    assert math.isclose(report["metrics"]["objective"], _expected(name)["optimal_objective"], rel_tol=1e-9)
    assert len(err) == 1 and "consistent" in err[0]


def _first_multi_node_path(doc: dict) -> tuple[int, int]:
    for ri, r in enumerate(doc["routes"]):
        for ti, t in enumerate(r["tasks"]):
            if len(t.get("path") or []) >= 3:
                return ri, ti
    raise AssertionError("no task with a path of three or more nodes")


def _tamper_completion(doc):
    ri, ti = next((ri, ti) for ri, r in enumerate(doc["routes"]) for ti, _ in enumerate(r["tasks"]))
    doc["routes"][ri]["tasks"][ti]["completion"] += 1.0
    return f"routes[{ri}].tasks[{ti}].completion"


def _tamper_metric(doc):
    doc["metrics"]["makespan"] *= 0.9
    return "metrics.makespan"


def _tamper_objective(doc):
    doc["objective"] -= 1.0
    doc["metrics"]["objective"] -= 1.0
    return "objective"


def _tamper_path_detour(doc):
    ri, ti = _first_multi_node_path(doc)
    path = doc["routes"][ri]["tasks"][ti]["path"]
    path[1:1] = [path[1], path[0]]  # go forth and back: edges of the map, but not a shortest path
    return f"routes[{ri}].tasks[{ti}].path"


def _tamper_path_jump(doc):
    ri, ti = _first_multi_node_path(doc)
    t = doc["routes"][ri]["tasks"][ti]
    t["path"] = [t["path"][0], t["path"][-1]] if t["path"][0] != t["path"][-1] else t["path"]
    if len(t["path"]) == 2:  # skip the pickup node: must pass the pickup
        return f"routes[{ri}].tasks[{ti}].path"
    raise AssertionError("unexpected path shape")


def _tamper_violations(doc):
    doc["violations"] = [{"constraint": "balance", "amount": 1.0, "task": None, "agv": None}]
    return "violations"


def _tamper_status_infeasible(doc):
    doc["status"] = "infeasible"
    return "status: 'infeasible'"


def _tamper_swap_orders(doc):
    tasks = next(r["tasks"] for r in doc["routes"] if len(r["tasks"]) >= 2)
    tasks[0], tasks[1] = tasks[1], tasks[0]
    return "differs from the earliest timetable"


@pytest.mark.parametrize("tamper", [_tamper_completion, _tamper_metric, _tamper_objective, _tamper_path_detour,
                                    _tamper_path_jump, _tamper_violations, _tamper_status_infeasible,
                                    _tamper_swap_orders],
                         ids=lambda f: f.__name__.removeprefix("_tamper_"))
def test_evaluate_detects_a_tampered_solution(capsys, tmp_path, tamper):
    """Changed times, figures, paths or violations: exit 2, one line naming the field."""
    inst, sol = _solve_to_file(capsys, tmp_path, "ex-001-grid")
    doc = json.loads(sol.read_text())
    where = tamper(doc)
    sol.write_text(json.dumps(doc))
    rc, out, err = _run(capsys, "evaluate", str(inst), str(sol))
    assert rc == 2
    assert len(err) == 1 and str(sol) in err[0] and where in err[0], err
    report = json.loads(out)
    assert not report["consistent"] and report["problems"]


def test_evaluate_rejects_a_solution_of_another_instance(capsys, tmp_path):
    """The instance name must match: a solution file is not reusable across instances."""
    _inst, sol = _solve_to_file(capsys, tmp_path, "ex-000-grid")
    rc, out, err = _run(capsys, "evaluate", str(EXAMPLES / "ex-001-grid.json"), str(sol))
    assert rc == 2 and out == "" and len(err) == 1 and "instance" in err[0]


def test_evaluate_malformed_solution_file(capsys, tmp_path):
    """A solution with an unknown key or a wrong type is bad input (exit 2, field named)."""
    inst, sol = _solve_to_file(capsys, tmp_path, "ex-000-grid")
    doc = json.loads(sol.read_text())
    doc["routes"][0]["tasks"][0]["colour"] = "red"
    sol.write_text(json.dumps(doc))
    rc, _out, err = _run(capsys, "evaluate", str(inst), str(sol))
    assert rc == 2 and len(err) == 1 and "routes[0] (agv0).tasks[0]" in err[0] and "colour" in err[0]
    sol.write_text("[1, 2")
    rc, _out, err = _run(capsys, "evaluate", str(inst), str(sol))
    assert rc == 2 and len(err) == 1 and "not valid JSON" in err[0]


def _subcommands() -> list[str]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(sub.choices)


def test_every_subcommand_listed():
    """The commands of spec section 6 that exist in this build have a parser."""
    assert {"solve", "validate", "evaluate", "solvers"} <= set(_subcommands())


@pytest.mark.parametrize("command", [None, *_subcommands()])
def test_help_works(capsys, command):
    """``--help`` exits 0 and prints a usage line for the top level and each subcommand."""
    argv = ["--help"] if command is None else [command, "--help"]
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: hybrid-sched")


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["frobnicate"],
        ["solve"],
        ["solve", "x.json", "--time-limit", "-1"],
        ["solve", "x.json", "--time-limit", "soon"],
        ["solve", "x.json", "--time-limit", "nan"],
        ["solve", "x.json", "--seed", "-3"],
        ["solve", "x.json", "--bogus-flag"],
        ["evaluate", "only-one.json"],
        ["validate"],
    ],
    ids=lambda a: " ".join(a) or "(none)",
)
def test_usage_errors_are_one_line_exit_2(capsys, argv):
    """Bad usage: exit 2, exactly one line on stderr, no usage dump, no traceback."""
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, lines
    assert "error" in lines[0] and "Traceback" not in captured.err
    assert captured.out == ""


def test_unknown_solver_is_bad_input(capsys):
    """``--solver nope``: exit 2 naming --solver and the known names."""
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / "ex-000-grid.json"), "--solver", "nope")
    assert rc == 2 and out == ""
    assert len(err) == 1 and "--solver" in err[0] and "brute" in err[0]


def test_unwritable_output_is_bad_input(capsys, tmp_path):
    """--output into a missing folder: exit 2, one line naming the file."""
    target = tmp_path / "no" / "such" / "dir" / "sol.json"
    rc, _out, err = _run(capsys, "solve", str(EXAMPLES / "ex-000-grid.json"), "--solver", "rule",
                         "-o", str(target))
    assert rc == 2 and len(err) == 1 and str(target) in err[0]


def test_solvers_command_lists_the_registry(capsys):
    """``hybrid-sched solvers``: one line per registered solver, its name and a one-line description."""
    from solvers import available

    rc, out, _err = _run(capsys, "solvers")
    assert rc == 0
    lines = out.splitlines()
    assert [ln.split()[0] for ln in lines] == available()
    for line in lines:
        name, _, text = line.partition("  ")
        assert len(text.strip()) > 10, line
        assert "``" not in text and ":func:" not in text and "module docstring" not in text, line


def test_time_limit_counts_from_each_in_process_call(capsys, monkeypatch):
    """A later main() call in the same process gets its whole --time-limit (not timed from the import)."""
    monkeypatch.setattr(cli, "_T0", cli._T0 - 3600.0)  # as if the module was imported an hour ago
    monkeypatch.setattr(cli, "_CALLS", 1)
    rc, out, _err = _run(capsys, "solve", str(EXAMPLES / "ex-001-grid.json"), "--solver", "brute",
                         "--time-limit", "60")
    assert rc == 0 and json.loads(out)["status"] == "optimal"


def test_console_script_subprocess(tmp_path):
    """The real entry point: exit 0, JSON on stdout, one summary line on stderr."""
    proc = subprocess.run([sys.executable, "-m", "hybrid_sched.cli", "solve", str(EXAMPLES / "ex-005-graph.json"),
                           "--solver", "brute", "--time-limit", "30"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "optimal"
    assert len(proc.stderr.splitlines()) == 1


def test_solve_cpsat_imports_neither_torch_nor_cvxpy(tmp_path):
    """``solve --solver cpsat`` keeps the heavy optional stacks out of the process."""
    out_file = tmp_path / "sol.json"
    code = (
        "import sys\n"
        "from hybrid_sched.cli import main\n"
        f"rc = main(['solve', {str(EXAMPLES / 'ex-000-grid.json')!r}, '--solver', 'cpsat', '--time-limit', '10',"
        f" '-o', {str(out_file)!r}])\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'cvxpy'})\n"
        "print(rc, ','.join(heavy))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rc, _, heavy = proc.stdout.strip().rpartition("\n")[2].partition(" ")
    assert rc == "0", proc.stderr
    assert heavy == "", f"solve --solver cpsat imported {heavy}"
    assert json.loads(out_file.read_text())["status"] == "optimal"


def test_process_age_counts_interpreter_start_up():
    """The console script times --time-limit from the process start, read from /proc (0 where there is none)."""
    from hybrid_sched import _platform

    age = _platform.process_age_s()
    assert 0.0 <= age < _platform.MAX_PLAUSIBLE_AGE_S
    proc = subprocess.run([sys.executable, "-c", "import time; time.sleep(0.3); from hybrid_sched import _platform; "
                           "print(_platform.process_age_s())"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    if Path("/proc/self/stat").exists():
        assert 0.3 <= float(proc.stdout) < _platform.MAX_PLAUSIBLE_AGE_S
    else:
        assert float(proc.stdout) == 0.0


# -- the terminal view ---------------------------------------------------------------------

def test_terminal_solve_prints_a_summary_and_no_json(capsys, monkeypatch):
    """stdout a terminal, no --output: a short human summary on stdout, no JSON, nothing on stderr."""
    monkeypatch.setattr(cli, "_stdout_is_terminal", lambda: True)
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / "ex-001-grid.json"), "--solver", "brute",
                        "--time-limit", "30")
    assert rc == 0 and err == []
    assert not out.lstrip().startswith("{")
    lines = out.splitlines()
    assert lines[0] == "ex-001-grid: 5 tasks, 3 AGVs, grid map"
    assert lines[1].startswith("solver brute: optimal in ")
    exp = _expected("ex-001-grid")
    assert lines[2] == f"objective {exp['optimal_objective']:.6g} (bound {exp['optimal_objective']:.6g})"
    assert lines[3].startswith("makespan ") and "mean tardiness" in lines[3]
    orders = [ln for ln in lines if ln.startswith("  agv")]
    assert [ln.split(":")[0].strip() for ln in orders] == ["agv0", "agv1", "agv2"]
    served = [t for ln in orders for t in ln.split(": ", 1)[1].split(" -> ") if t != "(idle)"]
    assert sorted(served) == sorted(t["id"] for t in json.loads((EXAMPLES / "ex-001-grid.json").read_text())["tasks"])
    assert "--output" in lines[-1]


def test_terminal_solve_with_output_writes_the_json_and_says_where(capsys, monkeypatch, tmp_path):
    """stdout a terminal with --output: the JSON goes to the file, the summary names it; ``-o -`` forces JSON."""
    monkeypatch.setattr(cli, "_stdout_is_terminal", lambda: True)
    target = tmp_path / "sol.json"
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / "ex-014-infeasible.json"), "--solver", "rule",
                        "-o", str(target))
    assert rc == 4 and err == []
    assert json.loads(target.read_text())["status"] == "unknown"
    assert out.splitlines()[-1] == f"solution JSON written to {target}"
    assert any(ln.startswith("breaks balance") for ln in out.splitlines())
    rc, out, err = _run(capsys, "solve", str(EXAMPLES / "ex-001-grid.json"), "--solver", "rule", "-o", "-")
    assert rc == 0 and json.loads(out)["solver"] == "rule" and len(err) == 1


def test_terminal_detection_on_a_real_pty(tmp_path):
    """The console script on a pseudo-terminal prints the summary; the same command piped prints JSON."""
    import os
    import pty

    cmd = [sys.executable, "-m", "hybrid_sched.cli", "solve", str(EXAMPLES / "ex-005-graph.json"), "--solver",
           "brute", "--time-limit", "30"]
    leader, follower = pty.openpty()
    try:
        proc = subprocess.run(cmd, stdout=follower, stderr=subprocess.PIPE, timeout=120)
        os.close(follower)
        follower = -1
        chunks = []
        while True:
            try:
                chunk = os.read(leader, 65536)
            except OSError:  # EIO: the terminal's other end is closed and drained
                break
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(leader)
        if follower >= 0:
            os.close(follower)
    text = b"".join(chunks).decode().replace("\r\n", "\n")
    assert proc.returncode == 0, proc.stderr
    assert text.startswith("ex-005-graph: ") and "solver brute: optimal" in text and "{" not in text
    piped = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert json.loads(piped.stdout)["status"] == "optimal"


# -- hostile command lines -------------------------------------------------------------------

@pytest.mark.parametrize(
    ("make", "must_contain"),
    [
        (lambda d: d / "missing" / "sol.json", "does not exist"),
        (lambda d: d, "is a directory"),
        (lambda d: (d / "file").write_text("x") and d / "file" / "sol.json", "is not a folder"),
        (lambda d: Path("/proc/hybrid-sched-sol.json"), "cannot write in folder '/proc'"),
    ],
    ids=["missing-folder", "directory", "parent-is-a-file", "read-only-proc"],
)
def test_unwritable_output_is_refused_before_solving(capsys, tmp_path, make, must_contain):
    """An --output that cannot be written: exit 2 naming it, before the instance is read or a solver chosen."""
    target = make(tmp_path)
    rc, out, err = _run(capsys, "solve", str(tmp_path / "no-such-instance.json"), "--solver", "no-such-solver",
                        "-o", str(target))
    assert rc == 2 and out == "" and len(err) == 1, err
    assert err[0].startswith(f"hybrid-sched: error: {target}: --output: ") and must_contain in err[0], err


def test_read_only_output_file_is_refused(capsys, tmp_path):
    """An existing file that is not writable (mode 0444, and not root) or in a read-only folder."""
    import os

    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        target = folder / "sol.json"
        rc, _out, err = _run(capsys, "solve", str(EXAMPLES / "ex-000-grid.json"), "--solver", "rule",
                             "-o", str(target))
        if os.geteuid() == 0:  # the superuser may write there: then the solve succeeds and writes the file
            assert rc == 0 and json.loads(target.read_text())["solver"] == "rule"
        else:
            assert rc == 2 and len(err) == 1 and "cannot write in folder" in err[0]
    finally:
        folder.chmod(0o755)


def test_seed_range_is_what_the_solution_file_round_trips(capsys, tmp_path):
    """--seed above 2**53 - 1 is a usage error stating the range; 2**53 - 1 is written and read back exactly."""
    from hybrid_sched.solution import MAX_SEED

    with pytest.raises(SystemExit) as info:
        cli.main(["solve", str(EXAMPLES / "ex-001-grid.json"), "--seed", str(MAX_SEED + 1)])
    assert info.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--seed" in err[0] and f"from 0 to {MAX_SEED}" in err[0]
    target = tmp_path / "sol.json"
    rc, _out, _err = _run(capsys, "solve", str(EXAMPLES / "ex-001-grid.json"), "--solver", "ga", "--seed",
                          str(MAX_SEED), "--time-limit", "3", "-o", str(target))
    assert rc == 0
    assert json.loads(target.read_text())["seed"] == MAX_SEED
    assert float(MAX_SEED) == MAX_SEED  # exact as an IEEE double: every JSON reader keeps it
    rc, _out, err = _run(capsys, "evaluate", str(EXAMPLES / "ex-001-grid.json"), str(target))
    assert rc == 0, err


def test_solve_reads_standard_input():
    """``solve -``: the instance from standard input, JSON on stdout."""
    proc = subprocess.run([sys.executable, "-m", "hybrid_sched.cli", "solve", "-", "--solver", "brute",
                           "--time-limit", "30"], input=(EXAMPLES / "ex-001-grid.json").read_text(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["instance"] == "ex-001-grid"


def test_evaluate_reads_the_solution_from_standard_input(tmp_path, capsys):
    """``evaluate INSTANCE -``: the solution from standard input."""
    inst, sol = _solve_to_file(capsys, tmp_path, "ex-000-grid")
    proc = subprocess.run([sys.executable, "-m", "hybrid_sched.cli", "evaluate", str(inst), "-"],
                          input=sol.read_text(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["consistent"] is True
    assert proc.stderr.startswith("(standard input): consistent")


def test_standard_input_that_never_ends_is_cut_by_the_time_limit():
    """``solve -`` with a pipe left open: exit 2 naming standard input, within the time limit (not a hang)."""
    import time

    proc = subprocess.Popen([sys.executable, "-m", "hybrid_sched.cli", "solve", "-", "--time-limit", "2"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        proc.stdin.write('{"format": "hybrid-sched/instance@1", ')
        proc.stdin.flush()
        t0 = time.monotonic()
        rc = proc.wait(timeout=60)
        waited = time.monotonic() - t0
        err = proc.stderr.read()
    finally:
        proc.kill()
        proc.stdin.close()
        proc.stdout.close()
        proc.stderr.close()
    assert rc == 2, err
    assert err.splitlines() == ["hybrid-sched: error: (standard input): standard input did not end within the "
                                "time limit"]
    assert waited < 30  # generous: the limit is 2 s; a hang would run to the 60 s timeout


def test_train_without_torch_names_the_extra(tmp_path):
    """Without torch, ``train`` is exit 2 with one line naming the extra to install, not a traceback."""
    code = ("import sys\nsys.modules['torch'] = None  # as if torch were not installed\n"
            "from hybrid_sched.cli import main\n"
            f"sys.exit(main(['train', '--config', 'rl/configs/default.json', '--out', {str(tmp_path / 'run')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == ["hybrid-sched: error: train: needs torch, which is not installed: "
                                        "pip install 'hybrid-sched[train]'"]


@pytest.mark.parametrize(
    "argv",
    [
        ["solve", "x.json", "--time-limit", "soon"],
        ["validate", str(Path(__file__).resolve().parents[1] / "data" / "malformed" / "nan-speed.json")],
        ["solve", str(EXAMPLES / "ex-000-grid.json"), "--solver", "nope"],
        ["evaluate", str(EXAMPLES / "ex-000-grid.json"), str(EXAMPLES / "ex-000-grid.expected.json")],
    ],
    ids=["usage", "bad-file", "bad-flag-value", "bad-solution"],
)
def test_every_error_path_has_one_style(capsys, argv):
    """Usage errors, bad files, bad flags, bad solutions: one line ``hybrid-sched: error: [FILE: ]FIELD: ...``."""
    try:
        rc = cli.main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("hybrid-sched: error: "), err[0]


def test_closed_stdout_ends_quietly_with_sigpipe_code():
    """``hybrid-sched solvers | head -1``: a reader that goes away is not an internal error (exit 141, no message)."""
    proc = subprocess.Popen([sys.executable, "-c", "from hybrid_sched.cli import console_main; console_main()",
                             "solvers"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the child has imported anything: its first write meets a closed pipe
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err
    assert b"internal error" not in err and b"Traceback" not in err


def test_the_output_reserve_grows_with_the_instance_and_is_capped():
    """``solve`` keeps less of a short limit for a small solution file than for a large one, never above the cap."""
    from hybrid_sched.cli import OUTPUT_RESERVE_S, output_reserve_s

    sizes = [0, 10, 50, 200, 1000, 10_000]
    reserves = [output_reserve_s(n) for n in sizes]
    assert reserves == sorted(reserves)
    assert reserves[2] < 0.1 < OUTPUT_RESERVE_S == reserves[-1]
