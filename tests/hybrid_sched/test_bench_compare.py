"""Tests of the candidate comparison (hybrid_sched.bench.summary.candidate_comparison and its command line).

The expected figures are computed by hand in each test: the geometric mean as
a product of the ratios, the exact two-sided Wilcoxon p-value as twice the
number of sign patterns with a rank sum as small, over 2^n.
"""

from __future__ import annotations

import json
import math

import pytest

from hybrid_sched import bench
from hybrid_sched.bench import compare
from hybrid_sched.bench.summary import VERSUS_COLUMNS, candidate_comparison, compare_values


def _rec(inst: str, solver: str, obj: float | None, status: str = "feasible", seed: int = 0,
         bound: float | None = None, t: float = 1.0) -> dict:
    return {"key": bench.cell_key("s", inst, solver, seed, t), "suite": "s", "instance": inst,
            "instance_file": inst, "solver": solver, "seed": seed, "time_limit_s": t, "status": status,
            "objective": obj, "bound": bound, "metrics": None, "runtime_s": 0.1, "wall_s": 0.2}


# candidate c and other o: six wins of distinct ratios, one loss (ratio 1.2), one both-optimal instance
# (optimum 7 in the reference), one equal value short of the optimum, only-c, only-o and neither.
RATIOS = {"i0": 0.9, "i1": 0.8, "i2": 0.5, "i3": 0.6, "i4": 0.75, "i5": 0.4, "i7": 1.2}


def _records() -> list[dict]:
    recs = []
    for inst, ratio in RATIOS.items():
        recs += [_rec(inst, "o", 10.0), _rec(inst, "c", 10.0 * ratio)]
    recs += [_rec("i6", "o", 7.0), _rec("i6", "c", 7.0)]
    recs += [_rec("i8", "o", None, status="error"), _rec("i8", "c", 3.0)]
    recs += [_rec("i9", "o", 4.0), _rec("i9", "c", None, status="unknown")]
    recs += [_rec("i10", "o", None, status="unknown"), _rec("i10", "c", None, status="timeout")]
    recs += [_rec("i11", "o", 15.0), _rec("i11", "c", 15.0)]
    return recs


def test_hand_computed_counts_geomean_and_exact_wilcoxon():
    """Wins, ties, losses, the geometric mean over the non-optimal pairs and the exact p-value by hand."""
    (row,) = candidate_comparison(_records(), "c", {"i6": bench.Reference(7.0, 7.0)})
    assert set(VERSUS_COLUMNS) <= set(row)
    assert (row["candidate"], row["other"], row["instances"]) == ("c", "o", 12)
    # wins: i0-i5, i6 (both optimal), i8 (only c); losses: i7, i9 (only o); ties: i10 (neither), i11 (equal)
    assert (row["wins"], row["losses"], row["ties"]) == (8, 2, 2)
    assert (row["both_optimal"], row["only_candidate"], row["only_other"], row["neither"]) == (1, 1, 1, 1)
    assert row["win_share"] == pytest.approx(8 / 12)
    # the mean covers i0-i5, i7 and i11 (ratio 1); i6 is a both-optimal win left out
    assert row["ratio_n"] == 8
    assert row["geomean_ratio"] == pytest.approx((0.9 * 0.8 * 0.5 * 0.6 * 0.75 * 0.4 * 1.2 * 1.0) ** (1 / 8))
    # |log r| ranks: 0.9->1, 1.2->2, 0.8->3, 0.75->4, 0.6->5, 0.5->6, 0.4->7; the zero of i11 is dropped.
    # W+ = 2 (only 1.2 is positive); sign patterns of {1..7} with W+ <= 2: {}, {1}, {2}: p = 2 * 3 / 128.
    assert row["wilcoxon_p"] == pytest.approx(6 / 128)


def test_all_six_better_gives_p_one_in_thirty_two():
    """Six pairs all in the candidate's favour: exact two-sided p = 2 / 2^6; the mean is the product's root."""
    ratios = [0.9, 0.8, 0.5, 0.6, 0.75, 0.4]
    out = compare_values({f"i{k}": r for k, r in enumerate(ratios)}, {f"i{k}": 1.0 for k in range(6)}, {})
    assert (out["wins"], out["losses"], out["ties"], out["win_share"]) == (6, 0, 0, 1.0)
    assert out["geomean_ratio"] == pytest.approx(math.prod(ratios) ** (1 / 6))
    assert out["wilcoxon_p"] == pytest.approx(2 / 64)


def test_without_the_optimum_the_equal_pair_is_a_tie_in_the_mean():
    """With no reference, i6 (both at 7) is an equal pair: a tie, and a ratio of 1 in the mean."""
    (row,) = candidate_comparison(_records(), "c")
    assert (row["wins"], row["ties"], row["both_optimal"], row["ratio_n"]) == (7, 3, 0, 9)


def test_a_proven_bound_of_a_record_or_a_table_makes_both_optimal():
    """Both values at the best lower bound (a record's bound, or a lower_bounds entry) is a both-optimal win."""
    recs = [_rec("a", "o", 5.0, bound=5.0), _rec("a", "c", 5.0), _rec("b", "o", 6.0), _rec("b", "c", 6.0)]
    (row,) = candidate_comparison(recs, "c")
    assert (row["both_optimal"], row["wins"], row["ties"]) == (1, 1, 1)
    (row,) = candidate_comparison(recs, "c", lower_bounds={"b": 6.0})
    assert (row["both_optimal"], row["wins"], row["ratio_n"], row["geomean_ratio"]) == (2, 2, 0, None)
    # a bound below both values does not make them optimal
    (row,) = candidate_comparison(recs, "c", lower_bounds={"b": 5.5})
    assert row["both_optimal"] == 1


def test_a_failed_seed_takes_the_solver_value_away_and_time_limits_stay_apart():
    """A candidate with one failed seed of two has no value there; each time limit gives its own row."""
    recs = [_rec("a", "o", 5.0), _rec("a", "c", 4.0, seed=0), _rec("a", "c", None, status="error", seed=1),
            _rec("a", "o", 5.0, t=2.0), _rec("a", "c", 4.0, t=2.0)]
    rows = candidate_comparison(recs, "c")
    assert [(r["time_limit_s"], r["only_other"], r["wins"]) for r in rows] == [(1.0, 1, 0), (2.0, 0, 1)]


def _run_dir(tmp_path, records) -> str:
    d = tmp_path / "run"
    d.mkdir()
    (d / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return str(d)


def test_command_line_writes_the_table_and_checks_the_targets(tmp_path, capsys):
    """--candidate prints a markdown row with the figures and the targets missed; --check exits 1 then."""
    run = _run_dir(tmp_path, _records())
    ref = tmp_path / "ref.csv"
    ref.write_text("instance,optimal_objective,status,bound\ni6,7,optimal,7\ni11,,unknown,15\n")
    out = tmp_path / "cmp.md"
    assert compare.main(["--candidate", "c", run, "--reference", str(ref), "--out", str(out)]) == 0
    text = out.read_text()
    (line,) = [ln for ln in text.splitlines() if ln.startswith("| s |")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    row = dict(zip(VERSUS_COLUMNS + ("meets",), cells))
    # i11 now reaches its stated lower bound 15 as well: two both-optimal wins, 9 wins of 12
    assert (row["wins"], row["both_optimal"], row["ratio_n"]) == ("9", "2", "7")
    assert row["meets"] == "no (wins)"
    assert compare.main(["--candidate", "c", run, "--reference", str(ref), "--check", "--min-win-share", "0.7"]) == 0
    assert compare.main(["--candidate", "c", run, "--reference", str(ref), "--check"]) == 1
    capsys.readouterr()


@pytest.mark.parametrize("args,message", [
    (["--candidate", "nobody"], "--candidate: no record of solver 'nobody'"),
    (["--candidate", "c", "--reference", "MISSING.csv"], "MISSING.csv: cannot read"),
])
def test_command_line_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    """An unknown candidate or an unreadable reference: exit 2 and one line naming it."""
    run = _run_dir(tmp_path, _records())
    args = [a if a != "MISSING.csv" else str(tmp_path / a) for a in args]
    assert compare.main(args[:2] + [run] + args[2:]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
