"""The plain-Python instance check (``schema.quick_instance``) against the pydantic model it stands in for.

``quick_instance`` may accept a document only when ``InstanceModel`` accepts it, with the same values
(numbers as floats, defaults filled in); every other document goes to the model, whose first error is
the message. Both are run on every instance file of ``tests/data`` and on mutations of three of them
(each field replaced by values of other types and at the edges of its range, removed, an unknown key added).
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from hybrid_sched import schema
from hybrid_sched.instance import parse_instance

DATA = Path(__file__).resolve().parents[1] / "data"


def _json_or_none(path: Path):
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):  # the reader's refusals, tested elsewhere
        return None


INSTANCE_FILES = sorted(p for p in DATA.rglob("*.json")
                        if p.name != "expected.json" and ".solution" not in p.name
                        and ".expected" not in p.name and _json_or_none(p) is not None)
MUTATED = ["spec_examples/ex-000-grid.json", "spec_examples/ex-005-graph.json", "spec_examples/ex-007-euclid.json",
           "conflicts/lanes.instance.json"]
VALUES = [None, True, False, 0, 1, -1, 0.5, 2, 8, 8.5, 1e-7, 1e-6, 1e9, 1e9 + 1, -1e9, -1e9 - 1, 10**9, 10**10, "",
          "x", "a" * 256, "a" * 257, "\ud800", "é", [], [1], {}, {"x": 1}, "hard", "soft", "avoid", "off", "min",
          "euclidean", "hybrid-sched/instance@1", "r0c0", "..", "@"]


def _plain(obj):
    """A model or a namespace as nested dicts and lists (``from_`` as the model names it)."""
    if isinstance(obj, SimpleNamespace):
        return {k: _plain(v) for k, v in vars(obj).items()}
    if hasattr(obj, "model_dump"):
        return {k: _plain(getattr(obj, k)) for k in type(obj).model_fields}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _typed(value):
    """``value`` with the type of every number kept (``1 == 1.0`` but an int is not what the model gives)."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v) for v in value]
    return (type(value).__name__, value)


def _verdicts(doc):
    quick = schema.quick_instance(doc)
    try:
        model = schema.InstanceModel.model_validate(doc)
    except schema.ValidationError:
        model = None
    return quick, model


def _same(doc, where: str) -> bool:
    """The quick check and the model agree on ``doc``: both refuse, or both accept with the same values."""
    quick, model = _verdicts(doc)
    assert (quick is None) == (model is None), f"{where}: quick {'accepts' if quick else 'refuses'}, model " \
                                               f"{'accepts' if model else 'refuses'}"
    if quick is not None:
        assert _typed(_plain(quick)) == _typed(_plain(model)), where
    return quick is not None


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            yield from _paths(v, prefix + (i,))


def _parent(doc, path):
    for p in path[:-1]:
        doc = doc[p]
    return doc


@pytest.mark.parametrize("path", INSTANCE_FILES, ids=lambda p: str(p.relative_to(DATA)))
def test_every_instance_file_same_verdict_and_values(path):
    _same(_json_or_none(path), str(path))


def test_the_valid_files_take_the_quick_path():
    """The instances that are valid (not the malformed corpus) are all decided without pydantic."""
    valid = [p for p in INSTANCE_FILES if "malformed" not in p.parts]
    assert valid
    for p in valid:
        assert schema.quick_instance(json.loads(p.read_text(encoding="utf-8"))) is not None, p


@pytest.mark.parametrize("name", MUTATED)
def test_mutations_same_verdict_and_values(name):
    base = json.loads((DATA / name).read_text(encoding="utf-8"))
    accepted = refused = 0
    for path in list(_paths(base)):
        if not path:
            continue
        for value in VALUES + ["__delete__", "__extra__"]:
            doc = copy.deepcopy(base)
            parent = _parent(doc, path)
            if value == "__delete__":
                if isinstance(parent, dict):
                    del parent[path[-1]]
                else:
                    parent.pop(path[-1])
            elif value == "__extra__":
                target = parent[path[-1]]
                if not isinstance(target, dict):
                    continue
                target["unknown_key"] = 1
            else:
                parent[path[-1]] = value
            if _same(doc, f"{name} {path} = {value!r}"):
                accepted += 1
            else:
                refused += 1
    assert accepted and refused  # both sides of the check were reached


def test_defaults_filled_in_and_sections_added():
    doc = json.loads((DATA / MUTATED[0]).read_text(encoding="utf-8"))
    for key in ("objective", "constraints", "time_unit"):
        doc.pop(key, None)
    for t in doc["tasks"]:
        for key in ("release", "due", "pickup_service", "delivery_service", "weight"):
            t.pop(key, None)
    doc["objective"] = {"tardiness": {}}
    doc["constraints"] = {"penalty": {}}
    assert _same(doc, "defaults")


def test_the_same_instance_either_way(monkeypatch):
    doc = json.loads((DATA / MUTATED[1]).read_text(encoding="utf-8"))
    quick = parse_instance(doc)
    monkeypatch.setattr(schema, "quick_instance", lambda data: None)
    assert parse_instance(doc) == quick


def test_large_documents_go_to_the_model(monkeypatch):
    doc = json.loads((DATA / MUTATED[0]).read_text(encoding="utf-8"))
    assert schema.quick_instance(doc) is not None
    monkeypatch.setattr(schema, "QUICK_MAX_ENTRIES", len(doc["tasks"]) + len(doc["agvs"]) - 1)
    assert schema.quick_instance(doc) is None


def test_loading_a_valid_instance_imports_no_pydantic():
    """The start-up of ``solve``: a valid file is read and checked without importing pydantic."""
    code = ("import sys; from hybrid_sched.instance import load_instance; "
            f"load_instance({str(DATA / MUTATED[1])!r}); print('pydantic' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
