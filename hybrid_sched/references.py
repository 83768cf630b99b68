"""Reference tables of a suite: best known objective and best proven lower bound per instance.

``python -m hybrid_sched.references RESULTS_DIR --suite SUITE_DIR --out FILE.csv``
reads every ``results.jsonl`` under ``RESULTS_DIR`` (recursively; the record
format of :mod:`hybrid_sched.bench`) and writes one row per instance file of
``SUITE_DIR``:

- ``best_known``: the smallest objective of a record with a valid schedule
  (status ``optimal`` or ``feasible``), with the solver, the time limit and
  the results file of the record that found it (``best_found_by``:
  ``solver@T``; when several reach it within a relative ``1e-9``, the
  smallest time limit, then the solver name, then the file path comes first
  and ``best_ties`` counts the others);
- ``solver_bound``: the largest ``bound`` of a record that did not fail
  (status ``error`` or ``timeout`` records are ignored), or the objective of
  a record with status ``optimal``, with ``solver_bound_by`` and
  ``solver_bound_source`` likewise (first the largest bound, then the
  smallest time limit, then the solver, then the file); when no record
  proves a bound, the cells are empty and ``solver_bound_by`` says
  ``none proven``;
- ``single_task_bound``: :func:`single_task_bound` of the instance, a bound
  that needs no solver (empty when not computed);
- ``lower_bound``: the larger of the two, ``lower_bound_by`` naming which;
- ``gap_pct = 100 * (best_known - lower_bound) / |best_known|`` (``|.|``
  replaced by 1 when it is 0), empty without a bound;
- ``optimal``: ``yes`` when the bound reaches the best known value (within
  the same relative ``1e-9``), else ``no``; so the table also works as a
  ``hybrid-sched bench --reference`` file (columns ``instance``,
  ``best_known``, ``optimal``);
- ``records``: how many records of the instance were read; ``note``: a bound
  above the best known value (a solver bug) is named here.

A record belongs to an instance when its ``instance_file`` is the instance's
file name without ``.json`` and its ``suite`` is the suite folder's name.

Reading tables: :func:`read_reference_table` is the one reader of every table
of reference values (these ``reference.csv`` files, the ``optima.csv`` files of
``instances/tiny`` and ``instances/small``, a bench ``--reference`` file);
:func:`read_optima` keeps only the proven optima. The bench, ``rl.compare``,
``solvers.mip --check`` and the analysis scripts under ``benchmarks/`` call it.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_sched.errors import InputError

log = logging.getLogger(__name__)

RESULTS_FILE = "results.jsonl"
VALID_STATUSES = ("optimal", "feasible")
FAILED_STATUSES = ("error", "timeout")
TOLERANCE = 1e-9
COLUMNS = ("instance", "num_tasks", "num_agvs", "best_known", "best_found_by", "best_ties", "best_source",
           "solver_bound", "solver_bound_by", "solver_bound_source", "single_task_bound", "lower_bound",
           "lower_bound_by", "gap_pct", "optimal", "records", "note")
NONE_PROVEN = "none proven"
SINGLE_TASK = "single-task bound"


@dataclass(frozen=True)
class Found:
    """A value and where it came from."""

    value: float
    solver: str
    time_limit_s: float
    source: str

    @property
    def by(self) -> str:
        """``solver@T`` (T in seconds, as in the results key)."""
        return f"{self.solver}@{self.time_limit_s:g}s"


@dataclass(frozen=True)
class Reference:
    """Reference values of an instance.

    Attributes
    ----------
    best_known
        The best known objective (the optimum when it is proven); None: none known.
    optimal
        The proven optimal objective; None: not proven (or no schedule exists).
    infeasible
        True when the table says the instance is proven infeasible (``status`` column).
    """

    best_known: float | None = None
    optimal: float | None = None
    infeasible: bool = False


_FLAG_TRUE = {"true", "yes", "1", "y", "t", "optimal"}
_FLAG_FALSE = {"false", "no", "0", "n", "f", ""}
_NO_VALUE = {"", "infeasible", "n/a", "na", "none", "null", "-"}
_PROVEN_STATUSES = {"optimal", "infeasible"}


def read_reference_table(path: str | os.PathLike) -> dict[str, Reference]:
    """The reference values of a CSV table, by instance name (the one reader of such tables).

    Columns: ``instance`` and at least one of ``best_known``, ``optimal_objective``
    and ``optimal``; every other column is ignored, and lines starting with ``#``
    are comments. ``optimal`` holds either a flag (true/false, yes/no, 1/0: the
    best known value is proven optimal) or the optimal objective itself. An
    optional ``status`` column (``optimal``, ``infeasible``, or anything else)
    qualifies ``optimal_objective``: with ``infeasible`` the instance is proven
    infeasible, with another status the value is only a best known one. Empty
    cells, ``infeasible`` and ``n/a`` mean no value. Reads ``reference.csv``
    (written by :func:`write_rows`), the suites' ``optima.csv`` and the bench's
    ``--reference`` files alike.

    Raises
    ------
    InputError
        When the file cannot be read, lacks the columns, names an instance twice
        or holds a value that is not a finite number (naming the row and the column).
    """
    source = str(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            lines = [ln for ln in fh if not ln.startswith("#")]
        reader = csv.DictReader(lines)
        fields = [(f or "").strip() for f in (reader.fieldnames or [])]
        rows = list(reader)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source) from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise InputError(f"bad CSV: {exc}", source) from None
    if not fields:
        return {}
    if "instance" not in fields or not ({"best_known", "optimal_objective", "optimal"} & set(fields)):
        raise InputError(f"needs columns instance and best_known, optimal_objective or optimal (got {fields})",
                         source)

    def num(row: dict, col: str, n: int) -> float | None:
        text = (row.get(col) or "").strip()
        if text.lower() in _NO_VALUE:
            return None
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"row {n}, {col}: expected a number, got {text!r}", source) from None
        if not math.isfinite(value):
            raise InputError(f"row {n}, {col}: must be finite, got {text!r}", source)
        return value

    out: dict[str, Reference] = {}
    for n, raw in enumerate(rows, 2):
        row = {(k or "").strip(): v for k, v in raw.items()}
        name = (row.get("instance") or "").strip()
        if not name:
            raise InputError(f"row {n}, instance: empty", source)
        if name in out:
            raise InputError(f"row {n}, instance: {name!r} given twice", source)
        best = num(row, "best_known", n)
        opt = num(row, "optimal_objective", n)
        status = (row.get("status") or "").strip().lower()
        infeasible = status == "infeasible"
        if status and status not in _PROVEN_STATUSES and opt is not None:
            best, opt = (best if best is not None else opt), None  # a value without a proof
        flag = (row.get("optimal") or "").strip().lower()
        if flag in _FLAG_TRUE:
            opt = opt if opt is not None else best
        elif flag not in _FLAG_FALSE and "optimal" in row:
            opt = num(row, "optimal", n)
        if best is None:
            best = opt
        out[name] = Reference(best, opt, infeasible)
    return out


def read_optima(path: str | os.PathLike) -> dict[str, float]:
    """The proven optima of a reference table (:func:`read_reference_table`), by instance name."""
    return {name: ref.optimal for name, ref in read_reference_table(path).items() if ref.optimal is not None}


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= TOLERANCE * max(1.0, abs(a), abs(b))


def read_records(results_dir: str | os.PathLike) -> list[tuple[str, dict[str, Any]]]:
    """Every record of every ``results.jsonl`` under ``results_dir``, as ``(file, record)`` pairs.

    Raises
    ------
    InputError
        When the folder holds no results file, or a line is not a JSON object
        (naming the file and the line).
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise InputError("RESULTS_DIR: not a folder", str(root))
    files = sorted(root.rglob(RESULTS_FILE))
    if not files:
        raise InputError(f"RESULTS_DIR: no {RESULTS_FILE} under it", str(root))
    out: list[tuple[str, dict[str, Any]]] = []
    for path in files:
        with open(path, encoding="utf-8") as fh:
            for n, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except ValueError:
                    raise InputError(f"line {n}: not a JSON record", str(path)) from None
                if not isinstance(rec, dict):
                    raise InputError(f"line {n}: not a JSON object", str(path))
                out.append((str(path), rec))
    return out


def suite_instances(suite_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """``{"file", "name", "num_tasks", "num_agvs"}`` of every instance file of a suite folder."""
    from hybrid_sched.schema import INSTANCE_FORMAT

    folder = Path(suite_dir)
    if not folder.is_dir():
        raise InputError("--suite: not a folder", str(folder))
    out = []
    for path in sorted(folder.glob("*.json")):
        try:
            with open(path, encoding="utf-8") as fh:
                doc = json.load(fh)
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and doc.get("format") == INSTANCE_FORMAT:
            out.append({"file": path.name.removesuffix(".json"), "name": doc.get("name"),
                        "num_tasks": len(doc.get("tasks", [])), "num_agvs": len(doc.get("agvs", []))})
    if not out:
        raise InputError("--suite: folder holds no instance file (*.json)", str(folder))
    return out


def _number(rec: dict[str, Any], key: str) -> float | None:
    v = rec.get(key)
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return None


def single_task_bound(ci) -> float:
    """A lower bound on the objective of every schedule that serves all tasks, needing no solver.

    Each task ``j`` served by AGV ``a`` completes no earlier than when ``a``
    serves it first, straight from its start at ``available_at``
    (:func:`hybrid_sched.evaluator.serve`: shortest paths obey the triangle
    inequality and the timetable never idles): ``C_j >= L_j = min_a
    serve(a, j).completion``. Hence ``T_max >= max(max_j L_j, max_a
    available_at_a)``, the mean completion is ``>= mean_j L_j``, the distance
    is ``>= sum_j`` loaded leg, the tardiness price is ``>= sum_j alpha *
    weight_j * max(0, L_j - due_j)^k`` (0 with ``deadlines: off``) and the
    penalty is ``>= 0``; the weighted sum of these is the bound. It ignores
    every interaction between tasks, so it is tight only when one task's own
    earliest completion decides the makespan and no task is late.

    Parameters
    ----------
    ci
        A :class:`hybrid_sched.compiled.CompiledInstance`.
    """
    import numpy as np

    from hybrid_sched.evaluator import serve

    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    earliest = np.array([min(serve(ci, a, float(ci.available_at[a]), ci.agv_start[a], j)[3]
                             for a in range(ci.num_agvs)) for j in range(ci.num_tasks)])
    t_max = max(float(earliest.max()), float(np.max(ci.available_at)))
    bound = obj.makespan * t_max + obj.mean_completion * float(earliest.mean())
    bound += obj.distance * float(np.sum(ci.loaded_dist))
    if con.deadlines != "off":
        late = np.maximum(0.0, earliest - ci.due)  # due inf (none): 0
        bound += float(sum(obj.alpha * w * x**obj.k for w, x in zip(ci.weight.tolist(), late.tolist()) if x > 0))
    return bound


def reference_rows(records: Iterable[tuple[str, dict[str, Any]]], suite_dir: str | os.PathLike,
                   relative_to: str | os.PathLike | None = None,
                   single_task: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """The reference table of a suite (one dict per instance, keys :data:`COLUMNS`).

    Parameters
    ----------
    records
        ``(results file, record)`` pairs, e.g. from :func:`read_records`.
    suite_dir
        The suite folder; its name is the records' ``suite``.
    relative_to
        Results files are written relative to this folder (default: as given).
    single_task
        :func:`single_task_bound` per instance file name (without ``.json``);
        None or a missing name: not used.
    """
    suite = Path(suite_dir).name
    by_file: dict[str, list[tuple[str, dict]]] = {}
    for src, rec in records:
        if rec.get("suite") == suite:
            by_file.setdefault(str(rec.get("instance_file")), []).append((src, rec))

    def rel(src: str) -> str:
        if relative_to is None:
            return src
        try:
            return os.path.relpath(src, relative_to)
        except ValueError:
            return src

    rows = []
    for inst in suite_instances(suite_dir):
        recs = by_file.get(inst["file"], [])
        best: list[Found] = []
        bounds: list[Found] = []
        for src, r in recs:
            status = r.get("status")
            solver, limit = str(r.get("solver")), float(r.get("time_limit_s") or 0.0)
            obj, bound = _number(r, "objective"), _number(r, "bound")
            if status in VALID_STATUSES and obj is not None:
                best.append(Found(obj, solver, limit, rel(src)))
            if status in FAILED_STATUSES:
                continue
            if bound is not None:
                bounds.append(Found(bound, solver, limit, rel(src)))
            if status == "optimal" and obj is not None:
                bounds.append(Found(obj, solver, limit, rel(src)))
        row: dict[str, Any] = {c: "" for c in COLUMNS}
        row.update(instance=inst["file"], num_tasks=inst["num_tasks"], num_agvs=inst["num_agvs"], records=len(recs))
        notes = []
        b = None
        if best:
            low = min(f.value for f in best)
            ties = sorted((f for f in best if _close(f.value, low)), key=lambda f: (f.time_limit_s, f.solver, f.source))
            b = ties[0]
            row.update(best_known=repr(b.value), best_found_by=b.by, best_ties=len(ties) - 1, best_source=b.source)
        else:
            row.update(best_found_by="no schedule found")
        lb: Found | None = None
        if bounds:
            high = max(f.value for f in bounds)
            lb = min((f for f in bounds if _close(f.value, high)), key=lambda f: (f.time_limit_s, f.solver, f.source))
            row.update(solver_bound=repr(lb.value), solver_bound_by=lb.by, solver_bound_source=lb.source)
        else:
            row.update(solver_bound_by=NONE_PROVEN)
        single = (single_task or {}).get(inst["file"])
        low_value, low_by = (lb.value, lb.by) if lb is not None else (None, "")
        if single is not None:
            row["single_task_bound"] = repr(single)
            if low_value is None or single > low_value:
                low_value, low_by = single, SINGLE_TASK
        if low_value is not None:
            row.update(lower_bound=repr(low_value), lower_bound_by=low_by)
            if b is not None:
                row["gap_pct"] = f"{100.0 * (b.value - low_value) / (abs(b.value) if b.value != 0 else 1.0):.4f}"
                if low_value > b.value and not _close(low_value, b.value):
                    notes.append(f"bound {low_value:g} ({low_by}) is above the best known value {b.value:g}")
                    log.warning("%s/%s: bound %g above best known %g", suite, inst["file"], low_value, b.value)
        row["optimal"] = "yes" if (b is not None and low_value is not None
                                   and (low_value >= b.value or _close(low_value, b.value))) else "no"
        row["note"] = "; ".join(notes)
        rows.append(row)
    return rows


def write_rows(path: str | os.PathLike, rows: Sequence[dict[str, Any]]) -> None:
    """Write the table as CSV (columns :data:`COLUMNS`)."""
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, target)
    except OSError as exc:
        raise InputError(f"--out: cannot write: {exc.strerror}", str(path)) from None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hybrid_sched.references RESULTS_DIR --suite SUITE --out FILE.csv``."""
    p = argparse.ArgumentParser(prog="python -m hybrid_sched.references",
                                description="Best known objective and best proven lower bound of every instance "
                                "of a suite, from every results.jsonl under RESULTS_DIR.")
    p.add_argument("results_dir", help="folder searched recursively for results.jsonl files")
    p.add_argument("--suite", required=True, help="the suite folder (its name is the records' suite)")
    p.add_argument("--out", "-o", help="CSV file to write (default stdout)")
    p.add_argument("--no-single-task-bound", action="store_true",
                   help="do not compile the instances for the single-task bound")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        records = read_records(args.results_dir)
        single = None
        if not args.no_single_task_bound:
            from hybrid_sched.instance import load_instance

            single = {i["file"]: single_task_bound(load_instance(str(Path(args.suite) / f"{i['file']}.json")))
                      for i in suite_instances(args.suite)}
        rows = reference_rows(records, args.suite, relative_to=Path.cwd(), single_task=single)
        if args.out:
            write_rows(args.out, rows)
        else:
            w = csv.DictWriter(sys.stdout, fieldnames=COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
    except InputError as exc:
        print(f"python -m hybrid_sched.references: error: {exc}", file=sys.stderr)
        return 2
    bounded = sum(1 for r in rows if r["solver_bound"] != "")
    print(f"{args.out or 'stdout'}: {len(rows)} instances, {bounded} with a solver's lower bound, "
          f"{sum(1 for r in rows if r['optimal'] == 'yes')} proven optimal", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
