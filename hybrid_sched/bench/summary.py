"""The summary of a sweep: a pure function of ``results.jsonl`` and the optional reference tables.

The summary (``summary.md``, ``summary.csv``, ``pairwise.csv``, per-instance
``instances.csv`` and PNG plots under ``plots/``) is a pure function of ``results.jsonl`` and the optional
reference tables, regenerated at the end of a sweep and by
``hybrid-sched bench --summarize OUT``. It covers every record of the file,
so several invocations (e.g. brute force on the tiny suite only, the other
solvers on every suite) can share one ``OUT`` and one summary; each
invocation's command line is appended to ``OUT/commands.txt``. Definitions:

- *best known* of an instance: the smallest objective of a valid schedule
  (status ``optimal`` or ``feasible``) over every record of the results file
  and every reference table (``best_known``, ``optimal_objective``);
- *proven optimum*: a reference ``optimal_objective`` (or ``best_known``
  flagged ``optimal``), the objective of a record with status ``optimal``, or
  the best known value when some record's proven bound reaches it;
- *gap* of a cell: ``100 * (objective - ref) / |ref|`` (``|ref|`` replaced by
  1 when it is 0), over the cells with a valid schedule;
- ``completion_std``: the population standard deviation (``ddof=0``) of the
  per-task completion times of the schedule, a descriptive statistic of the
  paper's tables, not an objective term;
- pairwise comparisons use, per instance, the mean objective over the seeds
  with a valid schedule; instances where both solvers have one are counted as
  wins/losses/ties (relative tolerance 1e-9) and enter a paired Wilcoxon
  signed-rank test (``scipy.stats.wilcoxon``; ``n/a`` when every pair ties or
  fewer than two pairs differ).
- a *candidate comparison* (:func:`candidate_comparison`, printed by
  ``python -m hybrid_sched.bench.compare --candidate NAME DIR``) sets one
  solver against each other one on the same suite and time limit, over the
  instances both were run on. A solver's value on an instance is its mean
  objective over its seeds, and only when every one of its seeds there has a
  valid schedule (else it has none there). An instance is a *win* of the
  candidate when its value is below the other's (relative tolerance 1e-9),
  when both values reach the instance's proven optimum (a reference optimum,
  a record with status ``optimal``, a best known value that a proven bound
  reaches) or, without a proven optimum, the best proven lower bound (of the
  records and of a reference table's ``lower_bound``), or when only the candidate has a
  value; a *loss* when the other's value is lower or only the other has one;
  else a tie (equal values short of a proven optimum, or neither has one).
  ``win_share`` = wins / instances. ``geomean_ratio`` = ``exp(mean log(c / o))``
  over the instances where both have a positive value and not both reach the
  optimum (``ratio_n`` of them); the both-optimal instances are wins left
  out of the mean. ``wilcoxon_p``: the two-sided Wilcoxon signed-rank test of
  those log ratios (``scipy.stats.wilcoxon``, zero differences dropped,
  exact distribution up to 50 non-zero pairs without ties; ``n/a`` with
  fewer than two non-zero log ratios).

Timing columns (``mean_runtime_s``, ``mean_wall_s``) are the only ones that
differ between an interrupted-then-resumed sweep and an uninterrupted one of
deterministic solvers, and between the two backends. The top level imports
only the standard library.
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from hybrid_sched.bench.results import FAILED_STATUSES, RESULTS_FILE, VALID_STATUSES, read_results
from hybrid_sched.errors import InputError
from hybrid_sched.references import Reference, read_reference_table

log = logging.getLogger(__name__)

TIMING_COLUMNS = ("mean_runtime_s", "mean_wall_s")
"""Summary columns that measure time and so differ between two runs of the same sweep."""
TIE_TOLERANCE = 1e-9
"""Relative difference below which two objectives tie."""


def read_reference(path: str) -> dict[str, Reference]:
    """A ``--reference`` table: :func:`hybrid_sched.references.read_reference_table` (the one reader)."""
    return read_reference_table(path)


def merge_references(tables: Iterable[dict[str, Reference]]) -> dict[str, Reference]:
    merged: dict[str, Reference] = {}
    for table in tables:
        for name, ref in table.items():
            old = merged.get(name, Reference())
            best = min((v for v in (old.best_known, ref.best_known) if v is not None), default=None)
            merged[name] = Reference(best, old.optimal if old.optimal is not None else ref.optimal)
    return merged


def _gap(obj: float, ref: float) -> float:
    return 100.0 * (obj - ref) / (abs(ref) if ref != 0 else 1.0)


def _mean(values: Sequence[float]) -> float | None:
    vals = [v for v in values if v is not None]
    return math.fsum(vals) / len(vals) if vals else None


def instance_references(records: Sequence[dict], reference: dict[str, Reference] | None = None
                        ) -> dict[tuple[str, str], Reference]:
    """Best known value and proven optimum per (suite, instance name), from the records and the reference.

    Reference rows match an instance by its name or its file name (without ``.json``).
    """
    reference = reference or {}
    refs: dict[tuple[str, str], Reference] = {}
    by_inst: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        by_inst[(r["suite"], r["instance"])].append(r)
    for (suite, name), recs in by_inst.items():
        ref = reference.get(name) or reference.get(recs[0].get("instance_file", "")) or Reference()
        vals = [r["objective"] for r in recs if r["status"] in VALID_STATUSES and r["objective"] is not None]
        best = min(vals + ([ref.best_known] if ref.best_known is not None else []), default=None)
        opt = ref.optimal
        if opt is None:
            proved = [r["objective"] for r in recs if r["status"] == "optimal" and r["objective"] is not None]
            if proved:
                opt = min(proved)
            elif best is not None:
                bounds = [r["bound"] for r in recs if r.get("bound") is not None]
                if bounds and max(bounds) >= best - TIE_TOLERANCE * max(1.0, abs(best)):
                    opt = best
        if opt is not None and best is not None and best < opt - 1e-6 * max(1.0, abs(opt)):
            log.warning("%s/%s: a schedule of objective %g beats the stated optimum %g", suite, name, best, opt)
        refs[(suite, name)] = Reference(best, opt)
    return refs


SUMMARY_COLUMNS = (
    "suite", "time_limit_s", "solver", "cells", "instances", "with_schedule", "optimal", "feasible",
    "infeasible", "unknown", "refused", "failed", "solved_share", "mean_objective", "mean_gap_best_pct",
    "mean_gap_opt_pct", "gap_opt_cells", "makespan", "mean_completion", "completion_std", "mean_tardiness",
    "tardiness_penalty", "penalty", "throughput_per_hour", "distance", "balance_ratio",
    "mean_runtime_s", "mean_wall_s",
)
PAIR_COLUMNS = ("suite", "time_limit_s", "solver_a", "solver_b", "pairs", "wins_a", "losses_a", "ties",
                "only_a", "only_b", "wilcoxon_p")
INSTANCE_COLUMNS = ("suite", "time_limit_s", "solver", "instance", "cells", "statuses", "mean_objective",
                    "best_known", "optimum", "gap_best_pct", "gap_opt_pct", "mean_runtime_s")
_FIGURES = ("makespan", "mean_completion", "mean_tardiness", "tardiness_penalty", "penalty",
            "throughput_per_hour", "distance", "balance_ratio")


def _instance_means(records: Sequence[dict]) -> dict[tuple, dict[str, float]]:
    """(suite, T, solver) -> instance -> mean objective over the seeds with a valid schedule."""
    acc: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r["status"] in VALID_STATUSES and r["objective"] is not None:
            acc[(r["suite"], float(r["time_limit_s"]), r["solver"])][r["instance"]].append(r["objective"])
    return {k: {i: math.fsum(v) / len(v) for i, v in d.items()} for k, d in acc.items()}


def _wilcoxon(a: Sequence[float], b: Sequence[float]) -> float | None:
    import numpy as np

    d = np.asarray(a, float) - np.asarray(b, float)
    scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))
    d[np.abs(d) <= TIE_TOLERANCE * scale] = 0.0
    if np.count_nonzero(d) < 2:
        return None
    from scipy.stats import wilcoxon

    try:
        p = float(wilcoxon(d, zero_method="wilcox").pvalue)
    except ValueError:
        return None
    return p if math.isfinite(p) else None


VERSUS_COLUMNS = ("suite", "time_limit_s", "candidate", "other", "instances", "wins", "ties", "losses",
                  "both_optimal", "only_candidate", "only_other", "neither", "win_share", "ratio_n",
                  "geomean_ratio", "wilcoxon_p")
"""Columns of :func:`candidate_comparison` rows."""


def _strict_means(records: Sequence[dict]) -> dict[tuple, dict[str, float | None]]:
    """(suite, T, solver) -> instance -> mean objective over the seeds, None unless every seed has a schedule."""
    acc: dict[tuple, dict[str, list[float | None]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        ok = r["status"] in VALID_STATUSES and r["objective"] is not None
        acc[(r["suite"], float(r["time_limit_s"]), r["solver"])][r["instance"]].append(r["objective"] if ok else None)
    return {k: {i: (None if any(x is None for x in v) else math.fsum(v) / len(v)) for i, v in d.items()}
            for k, d in acc.items()}


def _reaches(value: float, target: float | None) -> bool:
    return target is not None and value <= target + TIE_TOLERANCE * max(1.0, abs(target))


def _signed_rank_p(logs: Sequence[float]) -> float | None:
    """Two-sided Wilcoxon signed-rank p-value of ``logs`` (zeros dropped); None with < 2 non-zero values."""
    nonzero = [x for x in logs if abs(x) > TIE_TOLERANCE]
    if len(nonzero) < 2:
        return None
    from scipy.stats import wilcoxon

    p = float(wilcoxon(nonzero, zero_method="wilcox", alternative="two-sided").pvalue)
    return p if math.isfinite(p) else None


def compare_values(cand: dict[str, float | None], other: dict[str, float | None],
                   optimum: dict[str, float | None]) -> dict[str, Any]:
    """The candidate-comparison statistics of two solvers' per-instance values (module docstring).

    Parameters
    ----------
    cand, other
        Instance -> value (None: no valid schedule there); the instances
        compared are those of both mappings.
    optimum
        Instance -> proven optimal objective, or else the best proven lower
        bound (missing or None: neither known). Both values reaching it makes
        the instance a both-optimal win.

    Returns
    -------
    dict
        The counts, ``win_share``, ``ratio_n``, ``geomean_ratio`` and
        ``wilcoxon_p`` (None where undefined).
    """
    names = sorted(set(cand) & set(other))
    out = {"instances": len(names), "wins": 0, "ties": 0, "losses": 0, "both_optimal": 0, "only_candidate": 0,
           "only_other": 0, "neither": 0}
    logs: list[float] = []
    for name in names:
        c, o = cand[name], other[name]
        if c is None or o is None:
            kind = "neither" if c is None and o is None else ("only_other" if c is None else "only_candidate")
            out[kind] += 1
            out[{"neither": "ties", "only_other": "losses", "only_candidate": "wins"}[kind]] += 1
            continue
        opt = optimum.get(name)
        if _reaches(c, opt) and _reaches(o, opt):
            out["both_optimal"] += 1
            out["wins"] += 1
            continue
        tol = TIE_TOLERANCE * max(1.0, abs(c), abs(o))
        out["wins" if c < o - tol else "losses" if o < c - tol else "ties"] += 1
        if c > 0 and o > 0:
            logs.append(math.log(c / o))
    out["win_share"] = out["wins"] / len(names) if names else None
    out["ratio_n"] = len(logs)
    out["geomean_ratio"] = math.exp(math.fsum(logs) / len(logs)) if logs else None
    out["wilcoxon_p"] = _signed_rank_p(logs)
    return out


def candidate_comparison(records: Sequence[dict], candidate: str, reference: dict[str, Reference] | None = None,
                         lower_bounds: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """One row per (suite, time limit, other solver): the candidate against it (module docstring).

    A pure function of the records and the tables. Only (suite, time limit)
    pairs where the candidate has records give rows; columns
    :data:`VERSUS_COLUMNS`. The value both must reach to count as optimal is
    the instance's proven optimum, else its best lower bound: the largest
    ``bound`` of its records and of ``lower_bounds`` (instance name or file
    name -> a proven bound).
    """
    refs = instance_references(records, reference)
    means = _strict_means(records)
    lower_bounds = lower_bounds or {}
    best_bound: dict[tuple[str, str], float] = {}
    for r in records:
        key = (r["suite"], r["instance"])
        found = [b for b in (r.get("bound"), lower_bounds.get(r["instance"]),
                             lower_bounds.get(r.get("instance_file", ""))) if b is not None]
        if found:
            best_bound[key] = max(found + ([best_bound[key]] if key in best_bound else []))
    rows = []
    for suite, t, solver in sorted(means):
        if solver == candidate or (suite, t, candidate) not in means:
            continue
        optimum = {name: (ref.optimal if ref.optimal is not None else best_bound.get((s, name)))
                   for (s, name), ref in refs.items() if s == suite}
        stats = compare_values(means[(suite, t, candidate)], means[(suite, t, solver)], optimum)
        rows.append({"suite": suite, "time_limit_s": t, "candidate": candidate, "other": solver, **stats})
    return rows


def summarize(records: Sequence[dict], reference: dict[str, Reference] | None = None) -> dict[str, Any]:
    """The summary of a sweep: rows per (suite, time limit, solver), pairwise rows, failures.

    A pure function of the records (and the reference table): the order of
    the records does not matter.
    """
    records = sorted(records, key=lambda r: r["key"])
    refs = instance_references(records, reference)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["suite"], float(r["time_limit_s"]), r["solver"])].append(r)
    rows = []
    for (suite, t, solver), recs in sorted(groups.items()):
        valid = [r for r in recs if r["status"] in VALID_STATUSES and r["objective"] is not None]
        count = {s: sum(r["status"] == s for r in recs) for s in ("optimal", "feasible", "infeasible", "unknown",
                                                                    "refused")}
        ref_of = {r["key"]: refs[(r["suite"], r["instance"])] for r in valid}
        gaps_best = [_gap(r["objective"], ref_of[r["key"]].best_known) for r in valid
                     if ref_of[r["key"]].best_known is not None]
        gaps_opt = [_gap(r["objective"], ref_of[r["key"]].optimal) for r in valid
                    if ref_of[r["key"]].optimal is not None]
        row: dict[str, Any] = {
            "suite": suite, "time_limit_s": t, "solver": solver, "cells": len(recs),
            "instances": len({r["instance_file"] for r in recs}), "with_schedule": len(valid), **count,
            "failed": sum(r["status"] in FAILED_STATUSES for r in recs),
            "solved_share": (count["optimal"] + count["infeasible"]) / len(recs),
            "mean_objective": _mean([r["objective"] for r in valid]),
            "mean_gap_best_pct": _mean(gaps_best), "mean_gap_opt_pct": _mean(gaps_opt),
            "gap_opt_cells": len(gaps_opt),
            "completion_std": _mean([r.get("completion_std") for r in valid]),
            "mean_runtime_s": _mean([r.get("runtime_s") for r in recs]),
            "mean_wall_s": _mean([r.get("wall_s") for r in recs]),
        }
        for f in _FIGURES:
            row[f] = _mean([(r.get("metrics") or {}).get(f) for r in valid])
        rows.append(row)
    means = _instance_means(records)
    pairs = []
    for suite, t in sorted({(s, t) for s, t, _ in groups}):
        names = sorted({sv for s, tt, sv in groups if s == suite and tt == t})
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                ma, mb = means.get((suite, t, a), {}), means.get((suite, t, b), {})
                common = sorted(set(ma) & set(mb))
                xa, xb = [ma[k] for k in common], [mb[k] for k in common]
                wins = sum(x < y - TIE_TOLERANCE * max(1.0, abs(x), abs(y)) for x, y in zip(xa, xb))
                losses = sum(y < x - TIE_TOLERANCE * max(1.0, abs(x), abs(y)) for x, y in zip(xa, xb))
                pairs.append({"suite": suite, "time_limit_s": t, "solver_a": a, "solver_b": b,
                              "pairs": len(common), "wins_a": wins, "losses_a": losses,
                              "ties": len(common) - wins - losses, "only_a": len(set(ma) - set(mb)),
                              "only_b": len(set(mb) - set(ma)), "wilcoxon_p": _wilcoxon(xa, xb)})
    failures = [{"key": r["key"], "status": r["status"], "error": r.get("error")}
                for r in records if r["status"] in FAILED_STATUSES]
    per_instance = []
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        cells[(r["suite"], float(r["time_limit_s"]), r["solver"], r["instance"])].append(r)
    for (suite, t, solver, inst), recs in sorted(cells.items()):
        ref = refs[(suite, inst)]
        mean = means.get((suite, t, solver), {}).get(inst)
        per_instance.append({
            "suite": suite, "time_limit_s": t, "solver": solver, "instance": inst, "cells": len(recs),
            "statuses": " ".join(sorted(r["status"] for r in recs)), "mean_objective": mean,
            "best_known": ref.best_known, "optimum": ref.optimal,
            "gap_best_pct": None if mean is None or ref.best_known is None else _gap(mean, ref.best_known),
            "gap_opt_pct": None if mean is None or ref.optimal is None else _gap(mean, ref.optimal),
            "mean_runtime_s": _mean([r.get("runtime_s") for r in recs]),
        })
    return {"rows": rows, "pairs": pairs, "failures": failures, "references": refs, "means": means,
            "instances": per_instance}


def _fmt(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow(["" if row[c] is None else (repr(row[c]) if isinstance(row[c], float) else row[c])
                        for c in columns])
    os.replace(tmp, path)


def _markdown(summary: dict[str, Any], source: str) -> str:
    lines = [f"# Benchmark summary of `{source}`", "",
             "Generated by `hybrid-sched bench --summarize`; definitions in `hybrid_sched/bench/summary.py`. "
             "Objective figures are means over the cells with a valid schedule; gaps are in percent.", ""]
    key = SUMMARY_COLUMNS[:3]
    split = SUMMARY_COLUMNS.index("makespan")
    for heading, cols in (("Results and gaps", SUMMARY_COLUMNS[:split] + TIMING_COLUMNS),
                          ("The paper's figures (means over the cells with a valid schedule)",
                           key + tuple(c for c in SUMMARY_COLUMNS[split:] if c not in TIMING_COLUMNS))):
        lines += [f"## {heading}", ""]
        lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in summary["rows"]]
        lines.append("")
    lines += ["## Pairwise comparisons (per instance, mean objective over seeds)", ""]
    if summary["pairs"]:
        lines += ["| " + " | ".join(PAIR_COLUMNS) + " |", "|" + "---|" * len(PAIR_COLUMNS)]
        lines += ["| " + " | ".join(_fmt(p[c]) for c in PAIR_COLUMNS) + " |" for p in summary["pairs"]]
    else:
        lines.append("(fewer than two solvers)")
    lines += ["", "## Failed cells", ""]
    if summary["failures"]:
        lines += [f"- `{f['key']}`: {f['status']}: {f['error']}" for f in summary["failures"]]
    else:
        lines.append("none")
    return "\n".join(lines) + "\n"


def write_summary(out_dir: str | os.PathLike, reference: dict[str, Reference] | None = None, *,
                  plots: bool = True) -> dict[str, Any]:
    """Regenerate ``summary.md``, ``summary.csv``, ``pairwise.csv`` and the plots from ``results.jsonl``.

    Raises
    ------
    InputError
        When the folder holds no results file.
    """
    out = Path(out_dir)
    results = out / RESULTS_FILE
    if not results.is_file():
        raise InputError(f"--summarize: no {RESULTS_FILE} in this folder", str(out))
    records = read_results(results)
    summary = summarize(records, reference)
    _write_csv(out / "summary.csv", SUMMARY_COLUMNS, summary["rows"])
    _write_csv(out / "pairwise.csv", PAIR_COLUMNS, summary["pairs"])
    _write_csv(out / "instances.csv", INSTANCE_COLUMNS, summary["instances"])
    tmp = out / "summary.md.tmp"
    tmp.write_text(_markdown(summary, str(results)), encoding="utf-8")
    os.replace(tmp, out / "summary.md")
    if plots and summary["rows"]:
        from hybrid_sched.plot import plot_gap_vs_time, plot_performance_profile

        pdir = out / "plots"
        pdir.mkdir(exist_ok=True)
        for suite in sorted({r["suite"] for r in summary["rows"]}):
            plot_gap_vs_time([r for r in summary["rows"] if r["suite"] == suite], pdir / f"gap_vs_time_{suite}.png",
                             title=f"{suite}: mean gap to best known against time budget")
            for t in sorted({r["time_limit_s"] for r in summary["rows"] if r["suite"] == suite}):
                per_solver = {sv: m for (s, tt, sv), m in summary["means"].items() if s == suite and tt == t}
                solvers = sorted({r["solver"] for r in summary["rows"] if r["suite"] == suite
                                  and r["time_limit_s"] == t})
                instances = sorted({r["instance"] for r in records
                                    if r["suite"] == suite and float(r["time_limit_s"]) == t})
                plot_performance_profile({sv: per_solver.get(sv, {}) for sv in solvers}, instances,
                                         pdir / f"profile_{suite}_T{t:g}.png",
                                         title=f"{suite}, time limit {t:g} s: performance profile")
    return summary

