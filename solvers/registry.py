"""Registry: CLI names to solver classes, declared as data and imported lazily.

The solvers are entry points of the group ``hybrid_sched.solvers`` in
``pyproject.toml`` (``name = "module:Class"``), read from the installed
package's metadata: a name this project declares from its own
``entry_points.txt`` (:func:`_own_declared`, without :mod:`importlib.metadata`,
whose import took 20-40 ms of ``solve``'s start-up), any other name, and the
list of all, from every installed distribution's entry points with
:mod:`importlib.metadata` (a plugin may add solvers; a built-in name is this
project's, ``$HYBRID_SCHED_EXTRA_SOLVERS`` overrides it). This module names no
solver module itself, so the import rule (``solvers`` never imports ``rl``)
is checked on the declared targets by ``tests/test_layering.py``, not hidden
in strings here. A solver module is imported only when that solver is asked
for, which keeps ``hybrid-sched solve --solver cpsat`` free of cvxpy and
torch.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from functools import lru_cache

from hybrid_sched.errors import InputError

ENTRY_POINT_GROUP = "hybrid_sched.solvers"
"""The entry-point group holding the solvers (``[project.entry-points."hybrid_sched.solvers"]``)."""

EXTRA_SOLVERS_ENV = "HYBRID_SCHED_EXTRA_SOLVERS"
"""Environment variable adding solvers without editing this file: ``name=module:Class[,name2=...]``.

Meant for tests and experiments (e.g. a solver that crashes, to test the bench
harness in its worker processes); a name given there overrides a built-in one.
"""


_OWN_DIST_INFO = re.compile(r"hybrid[-_.]sched-[^-]+\.dist-info", re.IGNORECASE)
"""The metadata folder of this project's installed distribution (``hybrid_sched-0.1.0.dist-info``)."""


def _declared() -> dict[str, str]:
    """Name -> ``module:Class`` of every installed entry point of the group."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _parse_entry_points(text: str, group: str) -> dict[str, str]:
    """The ``name = value`` lines of section ``[group]`` of an ``entry_points.txt`` (an INI file)."""
    out: dict[str, str] = {}
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
        elif section == group and "=" in line:
            name, _, value = line.partition("=")
            out[name.strip()] = value.strip()
    return out


@lru_cache(maxsize=1)
def _own_declared() -> dict[str, str]:
    """Name -> ``module:Class`` of this project's own entry points of the group ({} when not found).

    Read from the first ``hybrid_sched-*.dist-info`` folder on ``sys.path`` (the distribution
    :mod:`importlib.metadata` would take for this project), with no import of it.
    """
    for entry in sys.path:
        folder = entry or "."
        try:
            names = sorted(n for n in os.listdir(folder) if _OWN_DIST_INFO.fullmatch(n))
        except OSError:  # not a folder (a zip file), or gone
            continue
        for name in names:
            try:
                with open(os.path.join(folder, name, "entry_points.txt"), encoding="utf-8") as fh:
                    return _parse_entry_points(fh.read(), ENTRY_POINT_GROUP)
            except (OSError, UnicodeDecodeError):
                return {}
    return {}


def _extra() -> dict[str, str]:
    """The solvers named in ``$HYBRID_SCHED_EXTRA_SOLVERS``."""
    targets = {}
    for item in filter(None, (s.strip() for s in os.environ.get(EXTRA_SOLVERS_ENV, "").split(","))):
        name, sep, target = item.partition("=")
        if not sep or ":" not in target or not name.strip():
            raise InputError(f"${EXTRA_SOLVERS_ENV}: expected name=module:Class, got {item!r}")
        targets[name.strip()] = target.strip()
    return targets


def _targets() -> dict[str, str]:
    """The declared solvers (this project's names its own) plus those named in ``$HYBRID_SCHED_EXTRA_SOLVERS``."""
    return {**_declared(), **_own_declared(), **_extra()}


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
    target = _extra().get(name) or _own_declared().get(name)
    if target is None:
        target = _target_of(name)
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def _target_of(name: str) -> str:
    """``module:Class`` of ``name`` among every registered solver (InputError when none has it)."""
    targets = _targets()
    if not targets:
        raise InputError(f"--solver: no solvers registered (entry points {ENTRY_POINT_GROUP!r} missing; "
                         "install the package: pip install -e .)")
    target = targets.get(name)
    if target is None:
        raise InputError(f"--solver: unknown solver {name!r} (choose from {', '.join(sorted(targets))})")
    return target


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
