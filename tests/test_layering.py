"""The direction of imports: hybrid_sched <- solvers <- rl (house style, "Layout").

Every source file of the three packages is parsed with :mod:`ast`; every
import it can make (module level or inside a function, ``import x``, ``from x
import y``, relative imports, ``__import__("x")`` and
``importlib.import_module("x")`` with a literal name) is checked against the
rule:

- nothing in ``hybrid_sched`` imports ``solvers`` or ``rl``, except the CLI
  (``hybrid_sched/cli.py``) and the bench harness (``hybrid_sched/bench/``, ``hybrid_sched/bench*.py``);
- ``solvers`` never imports ``rl``;
- the solver registry is data (entry points in ``pyproject.toml``): the registry module names no
  solver module, every target is a source file here, and the ``solvers`` targets import no ``rl``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hybrid_sched", "solvers", "rl")
FORBIDDEN = {"hybrid_sched": {"solvers", "rl"}, "solvers": {"rl"}, "rl": set()}


def _allowed_anything(path: Path) -> bool:
    rel = path.relative_to(ROOT).as_posix()
    return rel == "hybrid_sched/cli.py" or rel.startswith("hybrid_sched/bench/") or (
        rel.startswith("hybrid_sched/") and path.name.startswith("bench") and path.parent.name == "hybrid_sched")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """Every module name ``source`` (the code of ``module``) may import, with its line number."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.append((node.lineno, name))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            fname = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
            if fname in ("__import__", "import_module"):
                found.append((node.lineno, node.args[0].value))
    return found


def _source_files() -> list[Path]:
    files = []
    for pkg in PACKAGES:
        files += sorted((ROOT / pkg).rglob("*.py"))
    return files


def layering_problems(path: Path, source: str) -> list[str]:
    """The imports of one file that break the rule, as ``file:line imports name``."""
    layer = path.relative_to(ROOT).parts[0]
    if _allowed_anything(path):
        return []
    out = []
    for line, name in imported_modules(source, _module_name(path), path.name == "__init__.py"):
        if name.split(".")[0] in FORBIDDEN[layer]:
            out.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    return out


def test_packages_exist():
    """The walk sees the real source tree (a test over zero files proves nothing)."""
    files = _source_files()
    assert any(p.parent.name == "hybrid_sched" for p in files)
    assert any(p.parent.name == "solvers" for p in files)
    assert len(files) >= 10


@pytest.mark.parametrize("path", _source_files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_import_direction(path):
    """hybrid_sched imports no solvers/rl (except CLI and bench harness); solvers imports no rl."""
    problems = layering_problems(path, path.read_text(encoding="utf-8"))
    assert not problems, "layering broken: " + "; ".join(problems)


@pytest.mark.parametrize(
    ("rel", "code", "bad"),
    [
        ("hybrid_sched/evaluator.py", "import solvers.brute\n", True),
        ("hybrid_sched/evaluator.py", "def f():\n    from rl.env import X\n", True),
        ("hybrid_sched/plot.py", "import importlib\nimportlib.import_module('solvers.rule')\n", True),
        ("hybrid_sched/plot.py", "__import__('rl')\n", True),
        ("solvers/cpsat.py", "from rl import policy\n", True),
        ("solvers/sub/x.py", "from ...rl import policy\n", True),
        ("solvers/cpsat.py", "from . import base\nfrom .rule import dispatch_shortest_first\n", False),
        ("solvers/cpsat.py", "from hybrid_sched.evaluator import evaluate\n", False),
        ("hybrid_sched/cli.py", "from solvers import get_solver\nimport rl\n", False),
        ("hybrid_sched/bench_plots.py", "from solvers import available\n", False),
        ("rl/hybrid.py", "from solvers.cpsat import CpSatSolver\nfrom hybrid_sched import evaluate\n", False),
        ("hybrid_sched/rlish.py", "import rlcard\nimport solversx\n", False),
    ],
)
def test_the_checker_itself(rel, code, bad):
    """The checker flags forbidden imports in every spelling and nothing else."""
    assert bool(layering_problems(ROOT / rel, code)) == bad


# The solver registry is data: entry points of pyproject.toml, read by solvers/registry.py.

def _declared_entry_points() -> dict[str, str]:
    import tomllib

    from solvers.registry import ENTRY_POINT_GROUP

    doc = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return dict(doc["project"]["entry-points"][ENTRY_POINT_GROUP])


def test_registry_module_names_no_solver_module():
    """solvers/registry.py holds no string naming a module of rl (or any solver): the targets live in pyproject."""
    path = ROOT / "solvers" / "registry.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
    named = [s for s in strings if re.match(r"(rl|solvers)\.\w", s)]
    assert not named, f"solvers/registry.py names modules in strings: {named}"
    assert not layering_problems(path, path.read_text(encoding="utf-8"))


def test_entry_points_point_into_the_packages_and_are_installed():
    """Every declared solver is module:Class of a source file here, and the installed metadata is not stale."""
    from solvers.registry import _declared

    declared = _declared_entry_points()
    assert len(declared) >= 8
    for name, target in declared.items():
        module, sep, attr = target.partition(":")
        assert sep and attr.isidentifier(), f"{name}: {target!r} is not module:Class"
        assert module.split(".")[0] in PACKAGES, f"{name}: {module} is outside {PACKAGES}"
        rel = Path(*module.split("."))
        assert (ROOT / rel.with_suffix(".py")).is_file() or (ROOT / rel / "__init__.py").is_file(), \
            f"{name}: no source file for {module}"
    assert _declared() == declared, "installed entry points differ from pyproject.toml: rerun pip install -e ."


def test_solvers_entry_points_do_not_pull_in_rl():
    """Importing every solver declared in package solvers (in a fresh process) leaves rl unimported."""
    import subprocess
    import sys

    modules = sorted({t.partition(":")[0] for t in _declared_entry_points().values() if t.startswith("solvers.")})
    assert modules
    code = ("import importlib, sys\n"
            f"for m in {modules!r}:\n    importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m == 'rl' or m.startswith('rl.')))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", f"solvers modules imported rl: {proc.stdout.strip()}"
