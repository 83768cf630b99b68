"""The results file ``OUT/results.jsonl``: one JSON line per finished cell, written by the driver only.

Each record is appended as one complete line (one ``write``, then fsync), so
that a sweep killed at any moment loses at most the cells that were running,
and a rerun skips every cell already recorded. The top level imports only the
standard library.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

RESULTS_FILE = "results.jsonl"
VALID_STATUSES = ("optimal", "feasible")
"""Statuses of a cell with a valid schedule."""
FAILED_STATUSES = ("error", "timeout")
"""Statuses of a failed cell: the sweep goes on and exits with code 1."""

Record = Callable[[dict[str, Any]], bool]
"""What a backend calls with each finished cell's record (the driver appends it); True when the cell failed."""


def read_results(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Records of a results file, the last one per key, sorted by key.

    A line that is not a complete JSON object (a sweep killed in the middle
    of a write) is skipped with a warning.
    """
    by_key: dict[str, dict[str, Any]] = {}
    try:
        fh = open(path, encoding="utf-8")
    except FileNotFoundError:
        return []
    with fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                log.warning("%s:%d: skipping an incomplete line", path, n)
                continue
            if isinstance(rec, dict) and "key" in rec:
                by_key[rec["key"]] = rec
    return [by_key[k] for k in sorted(by_key)]


def append_record(path: str | os.PathLike, rec: dict[str, Any]) -> None:
    """Append one record as one complete line: one ``write``, flush, fsync."""
    line = json.dumps(rec, allow_nan=False, sort_keys=True) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        size = os.fstat(fd).st_size
        if size:
            with open(path, "rb") as fh:  # a line cut off by a kill must not swallow the next one
                fh.seek(size - 1)
                if fh.read(1) != b"\n":
                    line = "\n" + line
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)

