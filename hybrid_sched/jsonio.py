"""Guarded JSON reading: size cap, nesting cap, no giant integers, no NaN.

``json.loads`` on hostile text can recurse until the interpreter gives up,
spend quadratic time on a huge integer literal, or accept ``NaN``. Reading
goes through :func:`load_json_text` so that each of those is an
:class:`~hybrid_sched.errors.InputError` naming the file.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from hybrid_sched.errors import InputError

MAX_FILE_BYTES = 64 * 1024 * 1024
"""Largest instance or solution file accepted (64 MiB)."""
MAX_DEPTH = 32
"""Deepest nesting of arrays and objects accepted; the formats need 5."""
MAX_INT_DIGITS = 30
"""Longest integer literal accepted; every field fits in far fewer digits."""


def _max_depth(text: str) -> int:
    """Nesting depth of brackets outside strings (a linear scan, no recursion)."""
    depth = best = 0
    in_str = escape = False
    for ch in text:
        if in_str:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > best:
                best = depth
                if best > MAX_DEPTH:
                    return best
        elif ch in "]}":
            depth -= 1
    return best


def _parse_int(literal: str) -> int:
    if len(literal.lstrip("-")) > MAX_INT_DIGITS:
        raise ValueError(f"integer literal with {len(literal)} digits")
    return int(literal)


def _parse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a finite number")


def _parse_float(literal: str) -> float:
    value = float(literal)
    if not math.isfinite(value):
        raise ValueError(f"number {literal[:20]} overflows a float")
    return value


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """Object hook: a key given twice would silently drop a value, like a misspelt key."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"key {key!r} appears twice in one object")
        out[key] = value
    return out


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
        Empty, too deep, not JSON, with a key given twice in one object, or
        with non-finite or giant numbers.
    """
    if not text.strip():
        raise InputError("file is empty, expected a JSON object", source)
    if _max_depth(text) > MAX_DEPTH:
        raise InputError(f"JSON nested deeper than {MAX_DEPTH} levels", source)
    try:
        return json.loads(
            text,
            parse_int=_parse_int,
            parse_constant=_parse_constant,
            parse_float=_parse_float,
            object_pairs_hook=_reject_duplicate_keys,
        )
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})", source) from None
    except (ValueError, RecursionError) as exc:
        raise InputError(f"not acceptable JSON: {exc}", source) from None


def read_json_file(path: str | os.PathLike[str]) -> Any:
    """Read and parse a JSON file with a size cap and the guards of :func:`load_json_text`."""
    source = str(path)
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise InputError(f"file is {size} bytes, larger than the cap of {MAX_FILE_BYTES}", source)
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise InputError("no such file", source) from None
    except IsADirectoryError:
        raise InputError("is a directory, expected a JSON file", source) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise InputError(f"file is larger than the cap of {MAX_FILE_BYTES} bytes", source)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", source) from None
    return load_json_text(text, source)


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
