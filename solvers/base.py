"""The solver interface and the time budget.

Every solver is a class with a ``name`` and ``solve(ci, budget, seed)``
returning a :class:`hybrid_sched.solution.Solution` built through
:func:`hybrid_sched.solution.build_solution`. Solver-native objects never
leave their module.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.solution import Solution


@dataclass(frozen=True)
class Budget:
    """What a solver may spend.

    Attributes
    ----------
    time_limit_s
        Wall-clock seconds for the solve call.
    deadline
        Absolute ``time.monotonic()`` by which ``solve`` must return; derived
        from ``time_limit_s`` when not given. The CLI sets it so that start-up
        and output fit in the command's limit.
    iterations
        Optional cap on iterations (generations, LNS rounds) for solvers
        that have one; None means unlimited.
    workers
        Worker threads a solver may use (CP-SAT ``num_workers``).
    deterministic
        Ask for run-to-run reproducibility (same seed, same schedule),
        even at some cost in speed.
    """

    time_limit_s: float = 10.0
    deadline: float | None = None
    iterations: int | None = None
    workers: int = 2
    deterministic: bool = False

    def __post_init__(self) -> None:
        if self.deadline is None:
            object.__setattr__(self, "deadline", time.monotonic() + self.time_limit_s)

    def remaining(self) -> float:
        """Seconds left before the deadline (never negative)."""
        return max(0.0, self.deadline - time.monotonic())  # type: ignore[operator]

    def expired(self) -> bool:
        return self.remaining() <= 0.0


@runtime_checkable
class Solver(Protocol):
    """A scheduling algorithm: ``solve`` returns a :class:`Solution` within the budget."""

    name: str

    def solve(self, ci: CompiledInstance, budget: Budget, seed: int = 0) -> Solution: ...
