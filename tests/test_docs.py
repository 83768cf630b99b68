"""The user docs: every relative link resolves, the README stays short, its demo output is a committed run's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", ROOT / "benchmarks" / "README.md", ROOT / "instances" / "README.md",
               ROOT / "rl" / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "instances").glob("*/README.md")])
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _targets(doc: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", doc.read_text(encoding="utf-8"), flags=re.DOTALL)  # code blocks hold no links
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    missing = [t for t in _targets(doc) if not (doc.parent / t.split("#")[0]).exists()]
    assert not missing, f"{doc.relative_to(ROOT)} links to missing files: {missing}"


def test_docs_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in DOCS}
    assert {"README.md", "docs/results.md", "docs/rl.md", "docs/contract-readings.md"} <= names


def test_readme_is_a_users_readme():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.encode()) <= 9000
    for command in ("pip install -e . && hybrid-sched solve instances/demo/demo-warehouse.json",
                    "pip install -q -e '.[test]' && python -m pytest -n 2"):
        assert command in text


def test_readme_demo_output_is_the_committed_run():
    """The summary line the README quotes is the one benchmarks/micro/run.sh recorded."""
    run = (ROOT / "benchmarks" / "micro" / "demo-solve.txt").read_text(encoding="utf-8")
    summary = [ln for ln in run.splitlines() if ln.startswith("hybrid: ")]
    assert len(summary) == 1 and summary[0] in (ROOT / "README.md").read_text(encoding="utf-8")
    assert "# command: hybrid-sched solve instances/demo/demo-warehouse.json" in run


def test_readme_terminal_demo_is_the_committed_run():
    """The terminal summary the README quotes is benchmarks/light-install/terminal-demo.txt, line for line."""
    run = (ROOT / "benchmarks" / "light-install" / "terminal-demo.txt").read_text(encoding="utf-8").splitlines()
    shown = [ln for ln in run if not ln.startswith(("#", "$", "(exit"))]
    readme = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(shown) >= 5 and all(ln in readme for ln in shown)
