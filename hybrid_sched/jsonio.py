"""Guarded JSON reading: size cap, regular files or standard input, nesting cap, finite numbers, unique keys.

``json.loads`` on hostile text can recurse until the interpreter gives up,
spend quadratic time on a huge integer literal, accept ``NaN``, or keep the
last of two equal keys. Every JSON file of the project (instances,
solutions, training configs, checkpoint metadata) is read through
:func:`read_json_file` or :func:`load_json_text`, so that each of those is an
:class:`~hybrid_sched.errors.InputError` naming the file and the field path
(``tasks[3] (t4).due``), or the line and column where the text is not JSON.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import select
import stat
import sys
import time
from pathlib import Path
from typing import Any

from hybrid_sched.errors import STDIN, InputError

MAX_FILE_BYTES = 64 * 1024 * 1024
"""Largest instance or solution file accepted (64 MiB), standard input included."""
MAX_DEPTH = 32
"""Deepest nesting of arrays and objects accepted; the formats need 5."""
MAX_INT_DIGITS = 40
"""Longest integer literal accepted: a 128-bit RNG state in a training checkpoint has 39 digits;
far longer literals cost quadratic time (Python refuses 4,300 digits with a traceback)."""



def _max_depth(text: str) -> int:
    """Nesting depth of brackets outside strings, vectorised (a Python scan took 1 s on a 16 MB file).

    A quote opens or closes a string unless an odd run of backslashes
    precedes it; a bracket is outside every string where the count of such
    quotes before it is even. An unterminated string hides every bracket after it.
    """
    import numpy as np

    a = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    quotes = np.flatnonzero(a == ord('"'))
    if quotes.size and (a == ord("\\")).any():
        backslash = a == ord("\\")
        idx = np.arange(a.size)
        run = idx - np.maximum.accumulate(np.where(backslash, -1, idx))  # backslashes ending at each position
        quotes = quotes[(quotes == 0) | (run[quotes - 1] % 2 == 0)]
    opens = np.flatnonzero((a == ord("[")) | (a == ord("{")))
    closes = np.flatnonzero((a == ord("]")) | (a == ord("}")))
    brackets = np.concatenate((opens, closes))
    steps = np.concatenate((np.ones(opens.size, np.int32), -np.ones(closes.size, np.int32)))
    order = np.argsort(brackets, kind="stable")
    brackets, steps = brackets[order], steps[order]
    outside = np.searchsorted(quotes, brackets) % 2 == 0
    return int(max(0, np.cumsum(steps[outside]).max(initial=0)))


class _Refused:
    """A value the parser read but may not keep (NaN, an overflowing or giant number), left in place
    so that the walk after parsing can name its field path."""

    __slots__ = ("why",)

    def __init__(self, why: str):
        self.why = why


class _DuplicateKeys(dict):
    """An object that gave a key twice (its last values kept), left in place to name its path."""

    def __init__(self, pairs: list[tuple[str, Any]], key: str):
        super().__init__(pairs)
        self.key = key


def _field_path(parent: str, key: str | int, node: Any = None) -> str:
    """``parent[3] (t4)`` or ``parent.key``, the style of the schema's messages (a list entry named by its id)."""
    if isinstance(key, int):
        label = next((v for k in ("id", "agv", "task") if isinstance(node, dict)
                      and isinstance(v := node.get(k), str) and v), None)
        shown = "" if label is None else f" ({label if label.isprintable() else ascii(label)[1:-1]})"
        return f"{parent}[{key}]{shown}"
    name = key if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key) else json.dumps(key)
    return f"{parent}.{name}" if parent else name


def _first_refused(doc: Any) -> tuple[str, str] | None:
    """``(field path, why)`` of the first refused value or duplicated key in document order."""
    stack: list[tuple[str, Any]] = [("", doc)]
    while stack:
        path, node = stack.pop()
        if isinstance(node, _Refused):
            return path or "(top level)", node.why
        if isinstance(node, _DuplicateKeys):
            return path or "(top level)", f"key {node.key!r} appears twice in this object"
        if isinstance(node, dict):
            stack.extend((_field_path(path, k), v) for k, v in reversed(node.items()))
        elif isinstance(node, list):
            stack.extend((_field_path(path, i, v), v) for i, v in reversed(list(enumerate(node))))
    return None


def load_json_text(text: str, source: str) -> Any:
    """Parse JSON text with the guards of this module.

    Parameters
    ----------
    text
        The file's content.
    source
        Name of the file, used in error messages.

    Raises
    ------
    InputError
        Empty, too deep, not JSON (naming the line and column), with a key
        given twice in one object (naming the object's path), or with a
        non-finite or giant number (naming the field's path).
    """
    if not text.strip():
        raise InputError("file is empty, expected a JSON object", source)
    if _max_depth(text) > MAX_DEPTH:
        raise InputError(f"JSON nested deeper than {MAX_DEPTH} levels", source)
    refused = False

    def refuse(why: str) -> _Refused:
        nonlocal refused
        refused = True
        return _Refused(why)

    def parse_int(literal: str) -> int | _Refused:
        digits = len(literal.lstrip("-"))
        if digits > MAX_INT_DIGITS:
            return refuse(f"integer literal with {digits} digits (at most {MAX_INT_DIGITS})")
        return int(literal)

    def parse_float(literal: str) -> float | _Refused:
        value = float(literal)
        if not math.isfinite(value):
            shown = literal if len(literal) <= 20 else literal[:17] + "..."
            return refuse(f"number {shown} overflows a float (largest about 1.8e308)")
        return value

    def parse_constant(name: str) -> _Refused:
        return refuse(f"{name} is not a finite number (JSON has no NaN or Infinity)")

    def pairs_hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out = dict(pairs)
        if len(out) == len(pairs):
            return out
        seen: set[str] = set()
        key = next(k for k, _ in pairs if k in seen or seen.add(k))  # type: ignore[func-returns-value]
        nonlocal refused
        refused = True
        return _DuplicateKeys(pairs, key)

    try:
        doc = json.loads(text, parse_int=parse_int, parse_float=parse_float, parse_constant=parse_constant,
                         object_pairs_hook=pairs_hook)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})", source) from None
    except RecursionError:
        raise InputError(f"JSON nested deeper than {MAX_DEPTH} levels", source) from None
    if refused:
        found = _first_refused(doc)
        if found is not None:
            raise InputError(f"{found[0]}: {found[1]}", source)
    return doc


def _read_stdin(deadline: float | None, max_bytes: int) -> bytes:
    """Standard input up to ``max_bytes`` (+1 byte to see it is over), until ``deadline`` when given."""
    try:
        fd = sys.stdin.fileno()
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        fd = None
    if fd is None:  # a replaced sys.stdin (tests, notebooks): read what it holds
        stream = getattr(sys.stdin, "buffer", None)
        if stream is None:
            raise InputError("cannot read standard input", STDIN)
        return stream.read(max_bytes + 1)
    chunks: list[bytes] = []
    total = 0
    while total <= max_bytes:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise InputError("standard input did not end within the time limit", STDIN)
        chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
        if not chunk:
            break
        chunks.append(chunk)
        total += len(chunk)
    return b"".join(chunks)


def _read_regular_file(path: str | os.PathLike[str], source: str, max_bytes: int) -> bytes:
    """The bytes of a regular file up to the cap; a FIFO, device or socket is refused without blocking."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO's open would wait for a writer
    except FileNotFoundError:
        raise InputError("no such file", source) from None
    except IsADirectoryError:
        raise InputError("is a directory, expected a JSON file", source) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError("is a directory, expected a JSON file", source)
        if not stat.S_ISREG(st.st_mode):
            raise InputError("not a regular file (a FIFO, device or socket); give a file, or - for standard input",
                             source)
        if st.st_size > max_bytes:
            raise InputError(f"file is {st.st_size} bytes, larger than the cap of {max_bytes}", source)
        chunks, total = [], 0
        while total <= max_bytes:
            chunk = os.read(fd, min(1 << 24, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        return b"".join(chunks)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source) from None
    finally:
        os.close(fd)


def read_json_file(path: str | os.PathLike[str], *, deadline: float | None = None,
                   max_bytes: int | None = None) -> Any:
    """Read and parse a JSON file (``-``: standard input) with a size cap and the guards of :func:`load_json_text`.

    Parameters
    ----------
    path
        A regular file, or ``-`` for standard input.
    deadline
        A ``time.monotonic()`` value by which standard input must have ended
        (``solve --time-limit``); None waits for its end.
    max_bytes
        The size cap of this kind of file, standard input included
        (default :data:`MAX_FILE_BYTES`).

    Raises
    ------
    InputError
        A missing, unreadable or non-regular file, one over
        :data:`MAX_FILE_BYTES`, text that is not UTF-8, or any refusal of
        :func:`load_json_text`.
    """
    source = str(path)
    cap = MAX_FILE_BYTES if max_bytes is None else max_bytes
    raw = _read_stdin(deadline, cap) if source == STDIN else _read_regular_file(path, source, cap)
    if len(raw) > cap:
        raise InputError(f"file is larger than the cap of {cap} bytes", source)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", source) from None
    return load_json_text(text, source)


def check_writable(path: str | os.PathLike[str]) -> None:
    """Refuse an output path that :func:`write_json_atomic` could not write, before any work is done.

    Raises
    ------
    InputError
        The path is a directory, its folder is missing or not a folder, or
        the folder (or an existing file there) is not writable.
    """
    source = str(path)
    p = Path(path)
    if p.is_dir():
        raise InputError("--output: is a directory, expected a file name", source)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.exists():
        raise InputError(f"--output: folder {str(folder)!r} does not exist", source)
    if not folder.is_dir():
        raise InputError(f"--output: {str(folder)!r} is not a folder", source)
    if p.exists() and not p.is_file():
        raise InputError("--output: exists and is not a regular file", source)
    # A probe file, not os.access: the superuser passes access() on a read-only mount or in /proc.
    probe = folder / f".{p.name}.probe{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise InputError(f"--output: cannot write in folder {str(folder)!r}: {exc.strerror}", source) from None
    os.close(fd)
    os.unlink(probe)
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError("--output: the existing file is not writable", source)


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    """Write JSON to ``path`` through a temporary file and a rename."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    with tmp.open("w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)
