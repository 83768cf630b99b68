"""Input validation: one malformed file per rule of spec section 2, one parametrised test.

Every file of ``tests/data/malformed/`` must be rejected by ``hybrid-sched
validate`` with exit code 2 and exactly one line on stderr that names the file
and the field (the substring listed in ``expected.csv``), with no traceback.
Hostile inputs too large to commit (deep nesting, giant integers, oversize
files) are made in ``tmp_path``.
"""

from __future__ import annotations

import copy
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hybrid_sched import cli, jsonio
from hybrid_sched.errors import InputError, InvalidInstanceError
from hybrid_sched.instance import load_instance, parse_instance

DATA = Path(__file__).resolve().parents[1] / "data" / "malformed"
EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md


def _expected() -> dict[str, str]:
    with (DATA / "expected.csv").open(newline="", encoding="utf-8") as fh:
        return {row["file"]: row["message_contains"] for row in csv.DictReader(fh)}


EXPECTED = _expected()

VALID = {
    "format": "hybrid-sched/instance@1",
    "name": "valid-base",
    "map": {
        "nodes": [{"id": "D", "x": 0.0, "y": 0.0}, {"id": "P1", "x": 4.0, "y": 0.0}],
        "edges": [{"from": "D", "to": "P1"}],
    },
    "agvs": [{"id": "agv1", "start": "D"}],
    "tasks": [{"id": "t1", "pickup": "P1", "delivery": "D", "due": 60.0}],
}


def _validate(capsys, path: Path | str) -> tuple[int, list[str]]:
    rc = cli.main(["validate", str(path)])
    err = capsys.readouterr().err
    return rc, err.splitlines()


def _assert_one_line_error(rc: int, lines: list[str], path: Path | str, must_contain: str) -> None:
    assert rc == 2
    assert len(lines) == 1, lines
    line = lines[0]
    assert "Traceback" not in line
    assert str(path) in line, f"the message must name the file: {line}"
    assert must_contain in line, f"expected {must_contain!r} in: {line}"


def test_corpus_and_expected_table_agree():
    """Every malformed file has an expected message and every expected message a file."""
    files = {p.name for p in DATA.glob("*.json")}
    assert files == set(EXPECTED)
    assert len(files) >= 40


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_malformed_file_is_rejected_with_one_line_naming_the_field(capsys, name):
    """``validate`` exits 2 with one line naming the file and the field."""
    path = DATA / name
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, EXPECTED[name])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_malformed_file_raises_input_error_from_the_library(name):
    """The library raises an InputError (never a bare ValueError, KeyError or pydantic error)."""
    with pytest.raises(InputError) as info:
        load_instance(DATA / name)
    assert EXPECTED[name] in info.value.message
    assert info.value.source == str(DATA / name)


@pytest.mark.parametrize(
    "name", ["unknown-key-task.json", "nan-speed.json", "non-utf8-latin1.json", "not-json.json",
             "unreachable-one-way.json"])
def test_console_script_exit_code_and_stderr(name):
    """The real process: exit 2, one stderr line, nothing on stdout, no traceback."""
    path = DATA / name
    proc = subprocess.run([sys.executable, "-m", "hybrid_sched.cli", "validate", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    _assert_one_line_error(proc.returncode, lines, path, EXPECTED[name])


def test_valid_base_and_examples_pass(capsys, tmp_path):
    """The control: a valid file and every spec example validate with exit 0."""
    good = tmp_path / "good.json"
    good.write_text(json.dumps(VALID))
    examples = sorted(str(p) for p in EXAMPLES.glob("ex-*.json") if not p.name.endswith(".expected.json"))
    assert examples
    assert cli.main(["validate", str(good), *examples]) == 0
    assert capsys.readouterr().err.count(": ok,") == len(examples) + 1


def test_validate_stops_at_the_first_bad_file(capsys, tmp_path):
    """With several files, the bad one is named (exit 2) even after good ones."""
    good = tmp_path / "good.json"
    good.write_text(json.dumps(VALID))
    bad = DATA / "zero-speed.json"
    assert cli.main(["validate", str(good), str(bad)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("hybrid-sched: error: ") and str(bad) in err[-1]
    assert "speed" in err[-1]


def test_missing_file_and_directory(capsys, tmp_path):
    """A path that is not a readable file is bad input, not an internal error."""
    rc, lines = _validate(capsys, tmp_path / "nope.json")
    _assert_one_line_error(rc, lines, tmp_path / "nope.json", "no such file")
    rc, lines = _validate(capsys, tmp_path)
    _assert_one_line_error(rc, lines, tmp_path, "directory")


def test_deep_nesting_is_rejected_quickly(capsys, tmp_path):
    """10,000 nested arrays: a one-line error, no RecursionError."""
    path = tmp_path / "deep.json"
    path.write_text("[" * 10_000 + "]" * 10_000)
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "nested deeper than")


def test_deep_nesting_inside_a_field(capsys, tmp_path):
    """Deep nesting hidden in an otherwise valid instance (objects and arrays mixed)."""
    doc = json.dumps(VALID)
    deep = '{"a": [' * 5_000 + "1" + "]}" * 5_000
    path = tmp_path / "deep-field.json"
    path.write_text(doc[:-1] + ', "extra": ' + deep + "}")
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "nested deeper than")


def test_brackets_inside_strings_do_not_count_as_nesting(capsys, tmp_path):
    """A name full of brackets is a valid string, not nesting."""
    doc = dict(VALID, name="[[[[" * 20 + '\\"{{{{' * 10)
    path = tmp_path / "brackets.json"
    path.write_text(json.dumps(doc))
    assert _validate(capsys, path)[0] == 0


def test_giant_integer_literal(capsys, tmp_path):
    """A 5,000-digit integer (past Python's int-string limit) is a one-line error."""
    path = tmp_path / "giant-int.json"
    text = json.dumps(VALID).replace('"due": 60.0', '"due": ' + "9" * 5_000)
    assert "9" * 5_000 in text
    path.write_text(text)
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "digits")


def test_huge_exponent_float(capsys, tmp_path):
    """A float literal that overflows to infinity is rejected, not read as inf."""
    path = tmp_path / "huge-exp.json"
    path.write_text(json.dumps(VALID).replace('"due": 60.0', '"due": 1e99999'))
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "overflows")


def test_oversize_file_with_the_real_cap(capsys, tmp_path):
    """A (sparse) file above MAX_FILE_BYTES is refused before it is read (validate: by the instance cap, lower)."""
    path = tmp_path / "big.json"
    with path.open("wb") as fh:
        fh.truncate(jsonio.MAX_FILE_BYTES + 1)
    with pytest.raises(InputError, match="larger than the cap"):
        jsonio.read_json_file(path)
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "the cap")


def test_oversize_file_with_a_small_cap(capsys, tmp_path, monkeypatch):
    """A valid instance becomes too big when the cap is lowered under it."""
    path = tmp_path / "valid-but-big.json"
    path.write_text(json.dumps(VALID))
    monkeypatch.setattr(jsonio, "MAX_FILE_BYTES", 100)
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "larger than the cap of 100")


def test_duplicate_json_key_is_rejected():
    """A key given twice in one object would silently drop a value; the message names the object's path."""
    with pytest.raises(InputError, match=r"^x\.json: \(top level\): key 'due' appears twice"):
        jsonio.load_json_text('{"due": 1, "due": 2}', "x.json")
    with pytest.raises(InputError, match=r"^x\.json: a\[1\] \(q\)\.b: key 'c' appears twice"):
        jsonio.load_json_text('{"a": [{}, {"id": "q", "b": {"c": 1, "c": 2}}]}', "x.json")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"a": [1, {"b": NaN}]}', "a[1].b: NaN is not a finite number"),
        ('{"t": [{"id": "x", "due": -Infinity}]}', "t[0] (x).due: -Infinity is not a finite number"),
        ('{"a b": 1e999}', '"a b": number 1e999 overflows a float'),
        ("[1, " + "9" * 41 + "]", "[1]: integer literal with 41 digits"),
        ("NaN", "(top level): NaN is not a finite number"),
        ('{"x": 1,\n "y": nan}', "not valid JSON: Expecting value (line 2, column 7)"),
    ],
)
def test_refused_numbers_name_the_field_path(text, message):
    """NaN, Infinity, overflowing floats and giant integers name their field path.

    JSON syntax errors name the line and column instead.
    """
    with pytest.raises(InputError) as info:
        jsonio.load_json_text(text, "x.json")
    assert info.value.message.startswith(message), info.value.message


def test_depth_scan_skips_strings_and_escapes():
    """Brackets inside strings (escaped quotes included) are not nesting; an unterminated string hides the rest."""
    assert jsonio._max_depth('["[[[\\"[[", {"a": []}]') == 2 + 0 + 1 - 1 + 1
    assert jsonio._max_depth('["a\\\\", [[]]]') == 3  # an escaped backslash ends the string
    assert jsonio._max_depth('["abc [[[[') == 1
    assert jsonio._max_depth("[" * 40 + "]" * 40) == 40
    assert jsonio._max_depth("") == 0


SOLUTIONS = DATA / "solutions"


def _expected_solutions() -> dict[str, tuple[str, str]]:
    with (SOLUTIONS / "expected.csv").open(newline="", encoding="utf-8") as fh:
        return {row["file"]: (row["instance"], row["message_contains"]) for row in csv.DictReader(fh)}


EXPECTED_SOLUTIONS = _expected_solutions()


def test_solution_corpus_and_expected_table_agree():
    """Every malformed solution file has a row (instance, message) and every row a file."""
    assert {p.name for p in SOLUTIONS.glob("*.json")} == set(EXPECTED_SOLUTIONS)


@pytest.mark.parametrize("name", sorted(EXPECTED_SOLUTIONS))
def test_malformed_solution_file_is_refused_by_evaluate(capsys, name):
    """``evaluate`` exits 2 with one line naming the solution file and the field (or line and column)."""
    instance, message = EXPECTED_SOLUTIONS[name]
    path = SOLUTIONS / name
    rc = cli.main(["evaluate", str(DATA.parent / instance), str(path)])
    lines = capsys.readouterr().err.splitlines()
    _assert_one_line_error(rc, lines, path, message)
    assert lines[0].startswith("hybrid-sched: error: ")


def _subprocess_cli(*argv: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hybrid_sched.cli", *argv], capture_output=True, text=True,
                          timeout=kwargs.pop("timeout", 60), **kwargs)


def test_fifo_is_refused_without_blocking(tmp_path):
    """A FIFO (no writer) is refused at once: exit 2 naming the file, instead of waiting for a writer."""
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    proc = _subprocess_cli("validate", str(fifo))
    _assert_one_line_error(proc.returncode, proc.stderr.splitlines(), fifo, "not a regular file")


def test_character_device_is_refused(capsys):
    """/dev/zero would never end: a device is not a regular file."""
    rc, lines = _validate(capsys, "/dev/zero")
    _assert_one_line_error(rc, lines, "/dev/zero", "not a regular file")


def test_standard_input_is_read_with_dash():
    """``validate -`` reads the instance from standard input; errors name it as standard input."""
    proc = _subprocess_cli("validate", "-", input=json.dumps(VALID))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.startswith("(standard input): ok, valid-base")
    proc = _subprocess_cli("validate", "-", input=(DATA / "nan-speed.json").read_text())
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        "hybrid-sched: error: (standard input): agvs[1] (agv2).speed: NaN is not a finite number "
        "(JSON has no NaN or Infinity)"]


def test_standard_input_over_the_cap(capsys, monkeypatch):
    """Standard input is read up to the size cap, not without end."""
    import io

    class _Stdin:
        buffer = io.BytesIO(json.dumps(VALID).encode())

    monkeypatch.setattr(sys, "stdin", _Stdin())
    monkeypatch.setattr(jsonio, "MAX_FILE_BYTES", 100)
    rc, lines = _validate(capsys, "-")
    _assert_one_line_error(rc, lines, "(standard input)", "larger than the cap of 100 bytes")


def test_standard_input_given_twice_is_refused(capsys):
    """``-`` can be read once: two arguments of ``-`` are a usage error naming standard input."""
    rc = cli.main(["evaluate", "-", "-"])
    lines = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(lines) == 1 and "(standard input)" in lines[0] and "only once" in lines[0]


def test_checkpoint_json_goes_through_the_guarded_reader(tmp_path):
    """A checkpoint's .json metadata with NaN or a duplicate key is a CheckpointError naming the field."""
    import numpy as np
    from safetensors.numpy import save_file

    from rl.checkpoint import FORMAT, CheckpointError, load_checkpoint_arrays

    stem = tmp_path / "model"
    save_file({"model/w": np.zeros(2, dtype=np.float32)}, str(stem.with_suffix(".safetensors")))
    stem.with_suffix(".json").write_text(f'{{"format": "{FORMAT}", "config": {{"lr": NaN}}}}')
    with pytest.raises(CheckpointError, match=r"model\.json: checkpoint: config\.lr: NaN is not a finite number"):
        load_checkpoint_arrays(stem)
    stem.with_suffix(".json").write_text(f'{{"format": "{FORMAT}", "step": 1, "step": 2}}')
    with pytest.raises(CheckpointError, match=r"\(top level\): key 'step' appears twice"):
        load_checkpoint_arrays(stem)
    big_state = 2**128 - 1  # a PCG64 state: 39 digits, within the integer cap
    stem.with_suffix(".json").write_text(json.dumps({"format": FORMAT, "rng": {"state": big_state}}))
    assert load_checkpoint_arrays(stem)[1]["rng"]["state"] == big_state


def test_parse_instance_rejects_non_objects_and_names_the_source():
    """The pure parser works on dicts and names the source it is given."""
    for doc in ([], "x", 3, None):
        with pytest.raises(InvalidInstanceError, match=r"^src\.json: \(top level\): expected a JSON object"):
            parse_instance(doc, "src.json")


@pytest.mark.parametrize(
    ("path", "value", "must_contain"),
    [
        (("tasks", 0, "due"), -1.0, "tasks[0] (t1).due: must be >= 0"),
        (("agvs", 0, "speed"), [1.0], "agvs[0] (agv1).speed: must be a number"),
        (("agvs", 0, "max_distance"), -5, "agvs[0] (agv1).max_distance: must be > 0"),
        (("tasks", 0, "delivery_service"), "2", "tasks[0] (t1).delivery_service: must be a number"),
        (("name",), "", "name: must not be empty"),
        (("map", "edges", 0, "bidirectional"), None, "map.edges[0].bidirectional: must be true or false"),
    ],
)
def test_parse_instance_messages(path, value, must_contain):
    """Messages read ``field: what it must be (got value)``."""
    doc = copy.deepcopy(VALID)
    node = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    with pytest.raises(InvalidInstanceError) as info:
        parse_instance(doc, "m.json")
    assert must_contain in str(info.value)
    assert "(got " in str(info.value)


def test_pickup_equal_to_delivery_and_defaults_are_valid():
    """The permissive rules: same pickup and delivery node, every optional field omitted."""
    doc = copy.deepcopy(VALID)
    doc["tasks"] = [{"id": "t1", "pickup": "D", "delivery": "D"}]
    inst = parse_instance(doc)
    assert inst.tasks[0].due is None and inst.agvs[0].speed == 1.0
    assert inst.constraints.zeta == 1.5 and inst.objective.makespan == 1.0


def test_message_never_contains_pydantic_internals(capsys):
    """No pydantic model class names or documentation URLs leak into messages."""
    for name in sorted(EXPECTED):
        _rc, lines = _validate(capsys, DATA / name)
        line = lines[0]
        assert "Model" not in line and "pydantic" not in line and "https://" not in line, line
        assert os.linesep not in line


def test_huge_grid_is_refused_before_building_nodes(capsys, tmp_path):
    """A grid above MAX_GRID_CELLS is one line naming map.grid, not minutes and gigabytes."""
    from hybrid_sched.instance import MAX_GRID_CELLS

    side = int(MAX_GRID_CELLS**0.5) + 1
    doc = dict(VALID, map={"grid": ["." * side] * side}, agvs=[{"id": "a", "start": "r0c0"}],
               tasks=[{"id": "t", "pickup": "r0c1", "delivery": "r1c0"}])
    path = tmp_path / "huge-grid.json"
    path.write_text(json.dumps(doc))
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "map.grid:")
    assert "above the cap" in lines[0]


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d["tasks"][0].update(id="t\n1", pickup="nowhere"),
        lambda d: d["tasks"][0].update(id="t\r1", colour="red"),
        lambda d: d["agvs"][0].update(id="a\u2028b", start="nowhere"),
        lambda d: d["tasks"][0].update(id="t\n1", release=70.0),
    ],
    ids=["newline-id-bad-node", "cr-id-unknown-key", "line-separator-id", "newline-id-due"],
)
def test_ids_with_line_breaks_keep_the_message_on_one_line(capsys, tmp_path, mutate):
    """An id is echoed into the message escaped, so the error stays one line."""
    doc = copy.deepcopy(VALID)
    mutate(doc)
    path = tmp_path / "id.json"
    path.write_text(json.dumps(doc))
    rc, lines = _validate(capsys, path)
    _assert_one_line_error(rc, lines, path, "\\")
    assert len(lines[0].splitlines()) == 1


def test_ok_line_of_a_name_with_a_line_break(capsys, tmp_path):
    """The 'ok' summary of validate is one line per file too."""
    path = tmp_path / "name.json"
    path.write_text(json.dumps(dict(VALID, name="two\nlines")))
    rc, lines = _validate(capsys, path)
    assert rc == 0 and len(lines) == 1 and "two\\nlines" in lines[0]
