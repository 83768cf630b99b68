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
    "rl": "rl.solver:RlSolver",
    "hybrid": "rl.hybrid:HybridSolver",
    "hybrid-rl": "rl.hybrid:HybridRlSolver",
    "hybrid-rl-qp": "rl.hybrid:HybridRlQpSolver",
    "hybrid-rl-mip": "rl.hybrid:HybridRlMipSolver",
    "hybrid-nols": "rl.hybrid:HybridNoLsSolver",
    "hybrid-nomip": "rl.hybrid:HybridNoMipSolver",
    "ls": "solvers.local_search:LocalSearchSolver",
}


EXTRA_SOLVERS_ENV = "HYBRID_SCHED_EXTRA_SOLVERS"
"""Environment variable adding solvers without editing this file: ``name=module:Class[,name2=...]``.

Meant for tests and experiments (e.g. a solver that crashes, to test the bench
harness in its worker processes); a name given there overrides a built-in one.
"""


def _targets() -> dict[str, str]:
    """The registry plus the solvers named in ``$HYBRID_SCHED_EXTRA_SOLVERS``."""
    import os

    targets = dict(_REGISTRY)
    for item in filter(None, (s.strip() for s in os.environ.get(EXTRA_SOLVERS_ENV, "").split(","))):
        name, sep, target = item.partition("=")
        if not sep or ":" not in target or not name.strip():
            raise InputError(f"${EXTRA_SOLVERS_ENV}: expected name=module:Class, got {item!r}")
        targets[name.strip()] = target.strip()
    return targets


def available() -> list[str]:
    """Names of every registered solver."""
    return sorted(_targets())


def get_solver(name: str, **options):
    """Instantiate the solver registered under ``name``.

    Raises
    ------
    InputError
        When no solver has that name.
    """
    target = _targets().get(name)
    if target is None:
        raise InputError(f"--solver: unknown solver {name!r} (choose from {', '.join(available())})")
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)(**options)
