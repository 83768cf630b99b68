"""Every solver behind one interface (:class:`solvers.base.Solver`) and one registry."""

from solvers.base import Budget, Solver
from solvers.registry import available, get_solver

__all__ = ["Budget", "Solver", "available", "get_solver"]
