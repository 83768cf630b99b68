"""No import circle between the modules of hybrid_sched, solvers and rl (issue 9, "Structure").

Every source file of the three packages is parsed with :mod:`ast` (the
import finder of ``tests/test_layering.py``: module level and inside
functions, relative imports, ``__import__`` and ``importlib.import_module``
with a literal name). An import becomes an edge to the most specific module
of the three packages it names: ``from rl import env`` is an edge to
``rl.env``, ``from solvers import get_solver`` an edge to ``solvers`` (its
``__init__``). The implicit import of a parent package is not an edge (a
package's ``__init__`` importing its own submodules is no circle). A circle
is a strongly connected component of more than one module, or a module
importing itself.

A function-level import counts: it hides a circle from the import system,
not from the reader (``rl/train`` importing ``rl/compare`` which imports
``rl/train`` back is the same knot whether one side is deferred or not).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_layering import PACKAGES, ROOT, _module_name, imported_modules  # noqa: E402


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for pkg in PACKAGES for path in sorted((ROOT / pkg).rglob("*.py"))}


def _target(name: str, known: set[str]) -> str | None:
    """The most specific known module that an imported dotted name refers to."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in known:
            return candidate
    return None


def _imported_names(code: str, module: str, is_package: bool) -> list[str]:
    """Dotted names ``code`` imports: ``from pkg import sub`` gives ``pkg.sub`` when that is a module
    (decided by :func:`_target`), else ``pkg``; everything else as ``tests/test_layering.py`` finds it."""
    package = module if is_package else module.rpartition(".")[0]
    froms: dict[int, list[str]] = {}
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                full = ".".join([*base, node.module] if node.module else base)
            else:
                full = node.module or ""
            froms.setdefault(node.lineno, []).extend(f"{full}.{a.name}" for a in node.names)
    out = []
    for line, name in imported_modules(code, module, is_package):
        subs = [s for s in froms.get(line, []) if s.rpartition(".")[0] == name]
        out += subs if subs else [name]
    return out


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """Edges ``module -> modules it imports`` among ``sources`` (``name -> (code, is_package)``)."""
    known = set(sources)
    graph: dict[str, set[str]] = {m: set() for m in sources}
    for module, (code, is_package) in sources.items():
        for name in _imported_names(code, module, is_package):
            t = _target(name, known)
            if t is not None and not (t == module and is_package):  # ``from . import x`` inside an __init__
                graph[module].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with a circle (Tarjan's algorithm, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1 or node in graph[node]:
                    out.append(sorted(comp))
    return sorted(out)


def _tree_sources() -> dict[str, tuple[str, bool]]:
    return {m: (p.read_text(encoding="utf-8"), p.name == "__init__.py") for m, p in _modules().items()}


def test_the_graph_sees_the_tree():
    """The walk covers the three packages and finds their real edges (a graph of nothing has no circle)."""
    graph = import_graph(_tree_sources())
    assert {"hybrid_sched.evaluator", "solvers.cpsat", "rl.env"} <= set(graph)
    assert "hybrid_sched.compiled" in graph["hybrid_sched.evaluator"]
    assert "rl.env" in graph["rl.decode"]
    assert sum(len(v) for v in graph.values()) >= 50


def test_no_import_circle():
    """No module of hybrid_sched, solvers or rl reaches itself through imports (lazy ones included)."""
    found = cycles(import_graph(_tree_sources()))
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize(
    ("sources", "expected"),
    [
        # the knot of issue 9: train -> compare (lazy) -> train, train -> train_cli -> train
        ({"rl": ("", True),
          "rl.train": (("from rl.checkpoint import x\ndef f():\n    from rl.compare import read_optima\n"
                        "def g():\n    from rl.train_cli import cmd_train\n"), False),
          "rl.compare": ("def h():\n    from rl.train import load_agent\n", False),
          "rl.train_cli": ("def k():\n    from rl.train import train\n", False),
          "rl.checkpoint": ("", False)},
         [["rl.compare", "rl.train", "rl.train_cli"]]),
        # ``from pkg import module`` is an edge to the module; relative imports resolve
        ({"a": ("", True), "a.x": ("from a import y\n", False), "a.y": ("from . import x\n", False)},
         [["a.x", "a.y"]]),
        # a package importing its submodules, and a chain, are no circle
        ({"s": ("from s.reg import get\n", True), "s.reg": ("from s.base import B\n", False),
          "s.base": ("import h.ev\n", False), "h": ("", True), "h.ev": ("import numpy\n", False)},
         []),
        # importlib with a literal name counts
        ({"p": ("", True), "p.a": ("import importlib\nimportlib.import_module('p.b')\n", False),
          "p.b": ("import p.a\n", False)},
         [["p.a", "p.b"]]),
    ],
)
def test_the_checker_itself(sources, expected):
    """The checker finds circles through lazy, relative, from- and importlib imports, and nothing else."""
    assert cycles(import_graph(sources)) == expected
