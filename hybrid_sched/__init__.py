"""hybrid-sched: AGV fleet scheduling with exact solvers, baselines and a learned (IPPO) hybrid planner.

The domain layer: instance files, the compiled instance, the one evaluator,
solutions, generators and the CLI. Solvers live in the ``solvers`` package and
the learning code in ``rl``.

The names below are imported when first used (PEP 562), so that importing a
module of the package (the CLI's entry point first of all) does not import
numpy: ``hybrid-sched solve`` sets numpy's thread count before numpy is
loaded (:func:`hybrid_sched._platform.prefer_one_blas_thread`).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hybrid_sched.compiled import CompiledInstance, compile_instance
    from hybrid_sched.evaluator import Evaluation, evaluate
    from hybrid_sched.instance import Instance, load_instance, parse_instance, read_instance

_LAZY = {
    "CompiledInstance": "hybrid_sched.compiled",
    "compile_instance": "hybrid_sched.compiled",
    "Evaluation": "hybrid_sched.evaluator",
    "evaluate": "hybrid_sched.evaluator",
    "Instance": "hybrid_sched.instance",
    "load_instance": "hybrid_sched.instance",
    "parse_instance": "hybrid_sched.instance",
    "read_instance": "hybrid_sched.instance",
}
"""Name -> the module that defines it (``Instance`` is re-exported by :mod:`hybrid_sched.instance`)."""

__all__ = [
    "CompiledInstance",
    "Evaluation",
    "Instance",
    "compile_instance",
    "evaluate",
    "load_instance",
    "parse_instance",
    "read_instance",
]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
