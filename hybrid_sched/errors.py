"""The error hierarchy of hybrid_sched.

Every error a user can cause (a bad file, a bad flag) is an
:class:`InputError`; the CLI turns it into one line on stderr and exit code 2.
"""

from __future__ import annotations


class HybridSchedError(Exception):
    """Base class of every error raised on purpose by this project."""


class InputError(HybridSchedError, ValueError):
    """Bad input: a file, a field or a flag. Exit code 2 in the CLI.

    Parameters
    ----------
    message
        What is wrong, naming the field, the value and what was expected.
    source
        The file (or other origin) the input came from, if known.
    """

    def __init__(self, message: str, source: str | None = None):
        super().__init__(message)
        self.message = message
        self.source = source

    def __str__(self) -> str:
        return f"{self.source}: {self.message}" if self.source else self.message


class InvalidInstanceError(InputError):
    """An instance file breaks a rule of the contract (spec section 2)."""


class InvalidSolutionError(InputError):
    """A solution file breaks a rule of the contract (spec section 5)."""


class SolverRefusedError(InputError):
    """A solver declines an instance it cannot handle (e.g. above a size cap)."""


class SolverBugError(HybridSchedError, RuntimeError):
    """A solver claimed a schedule valid that the evaluator finds broken."""
