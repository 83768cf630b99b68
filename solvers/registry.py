"""Registry: CLI names to solver classes, declared as data and imported lazily.

The solvers are entry points of the group ``hybrid_sched.solvers`` in
``pyproject.toml`` (``name = "module:Class"``), read from the installed
package's metadata with :mod:`importlib.metadata`. This module names no
solver module itself, so the import rule (``solvers`` never imports ``rl``)
is checked on the declared targets by ``tests/test_layering.py``, not hidden
in strings here. A solver module is imported only when that solver is asked
for, which keeps ``hybrid-sched solve --solver cpsat`` free of cvxpy and
torch.
"""

from __future__ import annotations

import importlib
import os
from importlib.metadata import entry_points

from hybrid_sched.errors import InputError

ENTRY_POINT_GROUP = "hybrid_sched.solvers"
"""The entry-point group holding the solvers (``[project.entry-points."hybrid_sched.solvers"]``)."""

EXTRA_SOLVERS_ENV = "HYBRID_SCHED_EXTRA_SOLVERS"
"""Environment variable adding solvers without editing this file: ``name=module:Class[,name2=...]``.

Meant for tests and experiments (e.g. a solver that crashes, to test the bench
harness in its worker processes); a name given there overrides a built-in one.
"""


def _declared() -> dict[str, str]:
    """Name -> ``module:Class`` of every installed entry point of the group."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _targets() -> dict[str, str]:
    """The declared solvers plus those named in ``$HYBRID_SCHED_EXTRA_SOLVERS``."""
    targets = _declared()
    for item in filter(None, (s.strip() for s in os.environ.get(EXTRA_SOLVERS_ENV, "").split(","))):
        name, sep, target = item.partition("=")
        if not sep or ":" not in target or not name.strip():
            raise InputError(f"${EXTRA_SOLVERS_ENV}: expected name=module:Class, got {item!r}")
        targets[name.strip()] = target.strip()
    return targets


def available() -> list[str]:
    """Names of every registered solver."""
    return sorted(_targets())


def solver_class(name: str) -> type:
    """The class registered under ``name`` (its module is imported here).

    Raises
    ------
    InputError
        When no solver has that name, or none is registered at all (the
        package's metadata is missing: install it with ``pip install -e .``).
    """
    targets = _targets()
    if not targets:
        raise InputError(f"--solver: no solvers registered (entry points {ENTRY_POINT_GROUP!r} missing; "
                         "install the package: pip install -e .)")
    target = targets.get(name)
    if target is None:
        raise InputError(f"--solver: unknown solver {name!r} (choose from {', '.join(sorted(targets))})")
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def describe(cls: type) -> str:
    """One line about a solver class: its ``description`` attribute, else its docstring's first line."""
    text = getattr(cls, "description", None) or (cls.__doc__ or "").strip()
    return text.strip().splitlines()[0].strip() if text and text.strip() else ""


def get_solver(name: str, **options):
    """Instantiate the solver registered under ``name``.

    Raises
    ------
    InputError
        When no solver has that name.
    """
    return solver_class(name)(**options)
