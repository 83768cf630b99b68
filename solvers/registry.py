"""Registry: CLI names to solver classes, imported lazily.

Lazy imports keep ``hybrid-sched solve --solver cpsat`` from importing torch
(``rl`` solvers) or cvxpy.
"""

from __future__ import annotations

import importlib

from hybrid_sched.errors import InputError

_REGISTRY: dict[str, str] = {
    "rule": "solvers.rule:RuleSolver",
    "brute": "solvers.brute:BruteForceSolver",
    "ga": "solvers.ga:GeneticSolver",
    "cpsat": "solvers.cpsat:CpSatSolver",
    "mip": "solvers.mip:MipSolver",
    "routing": "solvers.routing:RoutingSolver",
}


def available() -> list[str]:
    """Names of every registered solver."""
    return sorted(_REGISTRY)


def get_solver(name: str, **options):
    """Instantiate the solver registered under ``name``.

    Raises
    ------
    InputError
        When no solver has that name.
    """
    target = _REGISTRY.get(name)
    if target is None:
        raise InputError(f"--solver: unknown solver {name!r} (choose from {', '.join(available())})")
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)(**options)
