"""The error hierarchy of hybrid_sched.

Every error a user can cause (a bad file, a bad flag) is an
:class:`InputError`; the CLI turns it into one line on stderr and exit code 2.
"""

from __future__ import annotations

PROG = "hybrid-sched"
"""The command's name, the first word of every error line."""

STDIN = "-"
"""The file name that means standard input (``hybrid-sched solve -``)."""

_LINE_BREAKS = str.maketrans({"\n": "\\n", "\r": "\\r", "\u2028": "\\u2028", "\u2029": "\\u2029",
                              "\x0b": "\\x0b", "\x0c": "\\x0c", "\x85": "\\x85"})


def display_source(source: str) -> str:
    """How a file is named in messages (``-`` is standard input)."""
    return "(standard input)" if source == STDIN else source


def error_line(message: str, source: str | None = None, *, kind: str = "error") -> str:
    """The one line of every error path: ``hybrid-sched: error: FILE: FIELD: message``.

    ``message`` starts with the field (``tasks[3].due: ...``) where there is
    one; line breaks in it (from a file name or an id) are escaped, so the
    error stays one line.
    """
    where = f"{display_source(source)}: " if source else ""
    return f"{PROG}: {kind}: {where}{message}".translate(_LINE_BREAKS)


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
        return f"{display_source(self.source)}: {self.message}" if self.source else self.message


class InvalidInstanceError(InputError):
    """An instance file breaks a rule of the contract (spec section 2)."""


class InvalidSolutionError(InputError):
    """A solution file breaks a rule of the contract (spec section 5)."""


class SolverRefusedError(InputError):
    """A solver declines an instance it cannot handle (e.g. above a size cap)."""


class SolverBugError(HybridSchedError, RuntimeError):
    """A solver claimed a schedule valid that the evaluator finds broken."""
