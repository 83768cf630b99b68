"""The light install: ``pip install -e .`` pulls no torch, and the default paths run without it.

pyproject.toml keeps torch in the ``train`` extra (and ray in ``ray``), both in
``test``; a process in which ``import torch`` fails (``sys.modules["torch"] =
None``, as when it is not installed) solves the demo with the default
``hybrid`` and with ``rl``, and ``train`` names the extra instead of a
traceback (tests/hybrid_sched/test_cli.py). The same in a real torch-free
virtual environment: benchmarks/light-install/run.sh.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "instances" / "demo" / "demo-warehouse.json"


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\s\[<>=!~;]", r, maxsplit=1)[0].lower() for r in requirements}


def test_torch_and_ray_are_extras_that_the_test_extra_includes():
    """torch (pinned) only in ``train``, ray only in ``ray``; ``test`` pulls both through ``hybrid-sched[...]``."""
    project = _project()
    extras = project["optional-dependencies"]
    assert not _names(project["dependencies"]) & {"torch", "ray"}
    assert extras["train"] == ["torch==2.13.0"]
    assert _names(extras["ray"]) == {"ray"}
    self_ref = [r for r in extras["test"] if r.startswith("hybrid-sched[")]
    assert len(self_ref) == 1
    assert set(self_ref[0][len("hybrid-sched["):-1].split(",")) == {"train", "ray"}


@pytest.mark.parametrize("solver", ["hybrid", "rl"])
def test_default_solvers_run_where_torch_cannot_be_imported(tmp_path, solver):
    """The demo solves (exit 0, a valid schedule) in a process where ``import torch`` fails, and never tries to."""
    out = tmp_path / "sol.json"
    code = (
        "import sys\n"
        "sys.modules['torch'] = None  # import torch now raises ImportError, as without the extra\n"
        "from hybrid_sched.cli import main\n"
        f"rc = main(['solve', {str(DEMO)!r}, '--solver', {solver!r}, '--time-limit', '10', '-o', {str(out)!r}])\n"
        "print(rc)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "0", proc.stderr
    doc = json.loads(out.read_text())
    assert doc["status"] in ("feasible", "optimal") and doc["violations"] == []
    assert not any("torch" in e for e in doc["stats"].get("errors", [])), doc["stats"]["errors"]
