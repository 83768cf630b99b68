"""Start-up of ``hybrid-sched solve`` (issue 10, item 5): what is not imported before the first incumbent.

Each check runs in a fresh interpreter (``sys.modules`` of the test process has everything).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from hybrid_sched import _platform
from hybrid_sched.compiled import _distinct
from solvers import registry


def _run(code: str, env: dict | None = None) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120,
                         env=env)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_importing_the_cli_imports_neither_numpy_nor_pydantic():
    code = ("import sys, hybrid_sched.cli; "
            "print(sorted(m for m in ('numpy', 'pydantic', 'importlib.metadata', 'scipy') if m in sys.modules))")
    assert _run(code) == "[]"


def test_the_package_names_are_there_when_asked_for():
    import hybrid_sched

    for name in hybrid_sched.__all__:
        assert getattr(hybrid_sched, name) is not None
    assert set(hybrid_sched.__all__) <= set(dir(hybrid_sched))
    assert _run("from hybrid_sched import *; print(load_instance.__module__, Evaluation.__name__)") == \
        "hybrid_sched.instance Evaluation"


def test_built_in_solvers_come_from_the_projects_own_entry_points():
    own = registry._own_declared()
    declared = registry._declared()
    assert own and {k: declared[k] for k in own} == own  # the same targets as importlib.metadata finds
    assert "hybrid" in own and "rule" in own
    code = ("import sys; from solvers.registry import solver_class; cls = solver_class('rule'); "
            "print(cls.__name__, 'importlib.metadata' in sys.modules)")
    assert _run(code) == "RuleSolver False"


def test_entry_points_file_parsing():
    text = ("[console_scripts]\nhybrid-sched = hybrid_sched.cli:console_main\n\n"
            "# a comment\n[hybrid_sched.solvers]\nrule = solvers.rule:RuleSolver\n ls=solvers.local_search:X \n"
            "[other]\nrule = nope:Nope\n")
    assert registry._parse_entry_points(text, "hybrid_sched.solvers") == {
        "rule": "solvers.rule:RuleSolver", "ls": "solvers.local_search:X"}


def test_an_extra_solver_overrides_a_built_in_name(monkeypatch):
    monkeypatch.setenv(registry.EXTRA_SOLVERS_ENV, "rule=solvers.local_search:LocalSearchSolver")
    assert registry.solver_class("rule").__name__ == "LocalSearchSolver"


def _clean_env() -> dict:
    return {k: v for k, v in os.environ.items() if k not in _platform.BLAS_THREAD_VARIABLES}


def test_one_blas_thread_unless_the_user_chose():
    code = ("import os; from hybrid_sched._platform import prefer_one_blas_thread as p; "
            "print(p(), os.environ.get('OPENBLAS_NUM_THREADS'))")
    assert _run(code, _clean_env()) == "True 1"
    assert _run(code, {**_clean_env(), "OMP_NUM_THREADS": "4"}) == "False None"
    assert _run(code, {**_clean_env(), "OPENBLAS_NUM_THREADS": "3"}) == "False 3"
    late = "import numpy, os; from hybrid_sched._platform import prefer_one_blas_thread as p; print(p())"
    assert _run(late, _clean_env()) == "False"  # numpy is loaded: too late, nothing changed


def test_distinct_is_unique():
    rng = np.random.default_rng(0)
    for size in (1, 5, 40):
        idx = rng.integers(0, size, size=int(rng.integers(1, 100)))
        assert np.array_equal(_distinct(idx, size), np.unique(idx))
