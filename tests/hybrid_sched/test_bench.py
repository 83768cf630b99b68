"""The benchmark harness: every cell once, resume after SIGKILL, failures recorded, a pure summary."""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from hybrid_sched import bench

TINY = Path(__file__).resolve().parents[2] / "instances" / "tiny"
OPTIMA = TINY / "optima.csv"
SUITE = ("tiny-01-wh-t3a1", "tiny-02-wh-t4a2", "tiny-13-graph-t3a1", "tiny-18-euclid-t3a2",
         "tiny-23-wh-t2a3-infeasible-balance")

FAKE_SOLVERS = '''
import os, signal, time


class Boom:
    name = "boom"

    def solve(self, ci, budget, seed=0):
        raise RuntimeError("boom on purpose")


class Hang:
    name = "hang"

    def solve(self, ci, budget, seed=0):
        while True:  # ignores its budget: only the watchdog ends it
            time.sleep(0.05)


class Segv:
    name = "segv"

    def solve(self, ci, budget, seed=0):
        os.kill(os.getpid(), signal.SIGSEGV)


class Linger:
    name = "linger"

    def solve(self, ci, budget, seed=0):
        import threading

        from solvers.rule import RuleSolver

        threading.Thread(target=time.sleep, args=(3600,), daemon=False).start()  # never joined
        return RuleSolver().solve(ci, budget, seed)
'''


SLOW_IMPORT = '''
import time

time.sleep(1.5)  # a heavy library import
IMPORTED_AT = time.monotonic()


class SlowImport:
    name = "slowimport"

    def solve(self, ci, budget, seed=0):
        raise RuntimeError(f"deadline minus import end = {budget.deadline - IMPORTED_AT:.3f} s")
'''


def _bench(*args: str, env: dict | None = None, wait: bool = True):
    cmd = [sys.executable, "-m", "hybrid_sched.cli", "bench", *args, "--no-progress"]
    if not wait:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)


def _lines(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "results.jsonl").read_text().splitlines() if ln.strip()]


def _csv(path: Path, drop: tuple[str, ...] = bench.TIMING_COLUMNS) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def _expected(name: str) -> float | None:
    """The brute-force optimum shipped in instances/tiny/optima.csv (None: proven infeasible)."""
    with open(OPTIMA, newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if r["instance"] == name)
    return float(row["optimal_objective"]) if row["status"] == "optimal" else None


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    """A suite folder of five tiny instances (grid, graph, euclidean; one infeasible) and two other files."""
    d = tmp_path_factory.mktemp("suite") / "tiny5"
    d.mkdir()
    for name in SUITE:
        (d / f"{name}.json").write_text((TINY / f"{name}.json").read_text())
    (d / "tiny-01-wh-t3a1.expected.json").write_text('{"optimal_objective": 71.0}')
    (d / "notes.json").write_text('{"format": "something-else"}')
    return d


@pytest.fixture(scope="module")
def full_run(suite, tmp_path_factory) -> Path:
    """An uninterrupted sweep: 5 instances x rule, brute x 2 seeds."""
    out = tmp_path_factory.mktemp("full")
    res = _bench(str(suite), "--solvers", "rule,brute", "--seeds", "2", "--time-limit", "5", "--jobs", "2",
                 "--out", str(out), "--reference", str(OPTIMA))
    assert res.returncode == 0, res.stderr
    return out


def test_every_cell_exactly_once(full_run):
    """results.jsonl holds each cell of the grid once, with its record fields; other formats are skipped."""
    recs = _lines(full_run)
    keys = Counter(r["key"] for r in recs)
    assert len(keys) == 5 * 2 * 2 and set(keys.values()) == {1}
    assert {Path(r["instance_path"]).stem for r in recs} == set(SUITE)
    for r in recs:
        assert r["suite"] == "tiny5" and r["time_limit_s"] == 5.0
        for field in ("instance", "solver", "seed", "status", "objective", "bound", "runtime_s", "wall_s",
                      "metrics", "completion_std", "error", "host"):
            assert field in r
        assert r["host"]["cpu_count"] >= 1


def test_records_match_the_oracle(full_run):
    """Brute-force cells carry the independently computed optimum; the infeasible instance is proven so."""
    for r in _lines(full_run):
        want = _expected(r["instance"])
        if r["solver"] == "brute":
            if want is None:
                assert r["status"] == "infeasible" and r["objective"] is None
            else:
                assert r["status"] == "optimal"
                assert r["objective"] == pytest.approx(want, rel=1e-6)
                assert r["metrics"]["objective"] == r["objective"]
        elif want is not None:
            assert r["objective"] >= want * (1 - 1e-9)


def test_completion_std_is_the_spread_of_task_completions(full_run):
    """completion_std is the population std of the solution's per-task completion times."""
    import numpy as np

    from hybrid_sched.instance import load_instance
    from solvers import Budget, get_solver

    ci = load_instance(TINY / "tiny-02-wh-t4a2.json")
    ev = get_solver("brute").solve(ci, Budget(time_limit_s=30.0), seed=0).evaluation
    rec = next(r for r in _lines(full_run) if r["instance"] == "tiny-02-wh-t4a2" and r["solver"] == "brute")
    assert rec["completion_std"] == pytest.approx(float(np.std(ev.completion)))
    assert rec["metrics"]["mean_completion"] == pytest.approx(float(np.mean(ev.completion)))


def test_summary_figures(full_run):
    """The brute rows have gap 0 to the optimum; rule never beats brute; Wilcoxon is a p-value or n/a."""
    rows = {r["solver"]: r for r in _csv(full_run / "summary.csv", drop=())}
    assert float(rows["brute"]["mean_gap_opt_pct"]) == pytest.approx(0.0, abs=1e-9)
    assert int(rows["brute"]["gap_opt_cells"]) == 8
    assert float(rows["brute"]["solved_share"]) == 1.0
    assert int(rows["brute"]["infeasible"]) == 2 and int(rows["brute"]["failed"]) == 0
    assert float(rows["rule"]["mean_gap_best_pct"]) >= 0.0
    (pair,) = _csv(full_run / "pairwise.csv", drop=())
    assert (pair["solver_a"], pair["solver_b"]) == ("brute", "rule")
    assert int(pair["losses_a"]) == 0 and int(pair["pairs"]) == 4
    assert int(pair["wins_a"]) + int(pair["ties"]) == 4
    per = {(r["solver"], r["instance"]): r for r in _csv(full_run / "instances.csv", drop=())}
    assert len(per) == 10
    for (solver, inst), r in per.items():
        want = _expected(inst)
        if want is None:
            assert r["mean_objective"] == "" and r["optimum"] == ""
        else:
            assert float(r["optimum"]) == pytest.approx(want)
            assert float(r["gap_opt_pct"]) >= -1e-9
            if solver == "brute":
                assert r["statuses"] == "optimal optimal" and float(r["gap_opt_pct"]) == pytest.approx(0, abs=1e-9)
    md = (full_run / "summary.md").read_text()
    assert "| tiny5 | 5 | brute |" in md and "## Failed cells" in md
    for png in ("gap_vs_time_tiny5.png", "profile_tiny5_T5.png"):
        assert (full_run / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rerun_skips_recorded_cells(full_run, suite):
    """A second run over a finished grid runs nothing and appends nothing."""
    before = (full_run / "results.jsonl").read_bytes()
    res = _bench(str(suite), "--solvers", "rule,brute", "--seeds", "2", "--time-limit", "5", "--out",
                 str(full_run), "--no-plots")
    assert res.returncode == 0, res.stderr
    assert (full_run / "results.jsonl").read_bytes() == before


def test_sigkill_then_resume_equals_uninterrupted(full_run, suite, tmp_path):
    """A sweep killed with SIGKILL after its first line, then rerun, has every cell once and the same summary."""
    out = tmp_path / "killed"
    args = (str(suite), "--solvers", "rule,brute", "--seeds", "2", "--time-limit", "5", "--jobs", "1",
            "--out", str(out), "--no-plots")
    proc = _bench(*args, wait=False)
    results = out / "results.jsonl"
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and proc.poll() is None:
        if results.exists() and results.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    partial = _lines(out)
    assert 1 <= len(partial) < 20, "the kill must land in the middle of the sweep"
    res = _bench(*args)
    assert res.returncode == 0, res.stderr
    keys = Counter(r["key"] for r in _lines(out))
    assert len(keys) == 20 and set(keys.values()) == {1}
    assert _csv(out / "summary.csv") == _csv(full_run / "summary.csv")
    assert _csv(out / "pairwise.csv") == _csv(full_run / "pairwise.csv")
    assert _csv(out / "instances.csv", drop=("mean_runtime_s",)) == _csv(full_run / "instances.csv",
                                                                         drop=("mean_runtime_s",))


def test_crash_and_hang_are_recorded_and_the_sweep_goes_on(tmp_path):
    """A raising, a hanging and a segfaulting solver become error/timeout records; exit code 1.

    A solver that returns but leaves a thread running is recorded normally.
    """
    (tmp_path / "fake_bench_solvers.py").write_text(FAKE_SOLVERS)
    (tmp_path / "fake_bench_slow.py").write_text(SLOW_IMPORT)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]),
               HYBRID_SCHED_EXTRA_SOLVERS="boom=fake_bench_solvers:Boom, hang=fake_bench_solvers:Hang,"
                                          "segv=fake_bench_solvers:Segv,linger=fake_bench_solvers:Linger,"
                                          "slowimport=fake_bench_slow:SlowImport")
    out = tmp_path / "out"
    res = _bench(str(TINY / "tiny-02-wh-t4a2.json"), str(TINY / "tiny-13-graph-t3a1.json"), "--solvers",
                 "boom,hang,segv,linger,slowimport,rule", "--time-limit", "0.5", "--watchdog-grace", "3", "--jobs", "2",
                 "--out", str(out), "--no-plots", env=env)
    assert res.returncode == 1, res.stderr
    recs = {(r["instance"], r["solver"]): r for r in _lines(out)}
    assert len(recs) == 12
    for inst in ("tiny-02-wh-t4a2", "tiny-13-graph-t3a1"):
        assert recs[inst, "rule"]["status"] == "feasible"
        assert recs[inst, "linger"]["status"] == "feasible"  # a leftover thread does not hold the worker
        assert recs[inst, "boom"]["status"] == "error"
        assert "RuntimeError: boom on purpose" in recs[inst, "boom"]["error"]
        assert recs[inst, "hang"]["status"] == "timeout"
        assert "watchdog" in recs[inst, "hang"]["error"]
        assert recs[inst, "segv"]["status"] == "error"
        assert "SIGSEGV" in recs[inst, "segv"]["error"]
        # the budget's clock starts after the solver module's import (1.5 s here; T = 0.5 s)
        slow = recs[inst, "slowimport"]
        assert slow["import_s"] >= 1.5
        assert float(slow["error"].split("= ")[1].split(" s")[0]) > 0.0
    (row,) = [r for r in _csv(out / "summary.csv") if r["solver"] == "hang"]
    assert row["failed"] == "2"
    md = (out / "summary.md").read_text()
    assert "boom on purpose" in md and "timeout" in md
    assert "boom" in res.stderr


def test_summarize_alone_reproduces_the_summary(full_run, tmp_path):
    """`bench --summarize DIR` regenerates the same summary from results.jsonl alone."""
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "results.jsonl").write_bytes((full_run / "results.jsonl").read_bytes())
    res = _bench("--summarize", str(copy), "--no-plots")
    assert res.returncode == 0, res.stderr
    assert (copy / "summary.csv").read_text() == (full_run / "summary.csv").read_text()
    body = [(d / "summary.md").read_text().split("\n", 1)[1] for d in (copy, full_run)]  # line 1 names the file
    assert body[0] == body[1]


def test_summary_is_independent_of_record_order(full_run):
    """The summary is a function of the set of records, not of the order the cells finished in."""
    recs = _lines(full_run)
    a = bench.summarize(recs)
    random.Random(3).shuffle(recs)
    b = bench.summarize(recs)
    assert a["rows"] == b["rows"] and a["pairs"] == b["pairs"]


def test_reference_table_sets_the_gaps(full_run, tmp_path):
    """A reference best_known below every result raises the gaps; accepted column spellings."""
    ref = tmp_path / "optima.csv"
    ref.write_text("instance,optimal_objective\ntiny-01-wh-t3a1,35.5\ntiny-23-wh-t2a3-infeasible-balance,\n")
    table = bench.read_reference(str(ref))
    assert table["tiny-01-wh-t3a1"] == bench.Reference(35.5, 35.5)
    assert table["tiny-23-wh-t2a3-infeasible-balance"] == bench.Reference(None, None)
    recs = [r for r in _lines(full_run) if r["instance"] == "tiny-01-wh-t3a1" and r["solver"] == "brute"]
    (row,) = bench.summarize(recs, table)["rows"]
    assert row["mean_gap_opt_pct"] == pytest.approx(100.0) and row["mean_gap_best_pct"] == pytest.approx(100.0)
    flags = tmp_path / "best.csv"
    flags.write_text("instance,best_known,optimal\na,10,true\nb,12,false\nc,7,6.5\n")
    t = bench.read_reference(str(flags))
    assert t == {"a": bench.Reference(10.0, 10.0), "b": bench.Reference(12.0, None), "c": bench.Reference(7.0, 6.5)}
    bad = tmp_path / "bad.csv"
    bad.write_text("name,value\na,1\n")
    with pytest.raises(bench.InputError, match="needs columns instance"):
        bench.read_reference(str(bad))
    bad.write_text("instance,best_known\na,fast\n")
    with pytest.raises(bench.InputError, match="row 2, best_known"):
        bench.read_reference(str(bad))


def _rec(inst: str, solver: str, obj: float | None, status: str = "feasible", seed: int = 0) -> dict:
    return {"key": bench.cell_key("s", inst, solver, seed, 1.0), "suite": "s", "instance": inst,
            "instance_file": inst, "solver": solver, "seed": seed, "time_limit_s": 1.0, "status": status,
            "objective": obj, "bound": None, "metrics": None, "runtime_s": 0.1, "wall_s": 0.2}


def test_pairwise_ties_and_wilcoxon():
    """All ties give n/a; consistent wins give a p-value; failures count as only_a / only_b."""
    tied = [_rec(f"i{k}", s, 10.0 + k) for k in range(6) for s in ("a", "b")]
    (p,) = bench.summarize(tied)["pairs"]
    assert (p["wins_a"], p["losses_a"], p["ties"], p["wilcoxon_p"]) == (0, 0, 6, None)
    better = [_rec(f"i{k}", "a", 10.0 + k) for k in range(8)] + [_rec(f"i{k}", "b", 11.0 + 2 * k) for k in range(8)]
    better += [_rec("i8", "a", 5.0), _rec("i8", "b", None, status="error")]
    (p,) = bench.summarize(better)["pairs"]
    assert (p["wins_a"], p["losses_a"], p["pairs"], p["only_a"], p["only_b"]) == (8, 0, 8, 1, 0)
    assert 0.0 < p["wilcoxon_p"] < 0.01
    one = [_rec("i0", "a", 1.0), _rec("i0", "b", 2.0)]
    assert bench.summarize(one)["pairs"][0]["wilcoxon_p"] is None


def test_seed_means_and_failure_counts():
    """Per-instance means average the seeds; error/timeout cells count as failed, refused ones do not."""
    recs = [_rec("i0", "a", 10.0, seed=0), _rec("i0", "a", 14.0, seed=1), _rec("i0", "a", None, "timeout", seed=2),
            _rec("i1", "a", None, "refused")]
    s = bench.summarize(recs)
    (row,) = s["rows"]
    assert row["mean_objective"] == 12.0 and row["failed"] == 1 and row["refused"] == 1
    assert s["means"][("s", 1.0, "a")] == {"i0": 12.0}
    assert [f["key"] for f in s["failures"]] == [recs[2]["key"]]


def test_incomplete_last_line_is_skipped_and_repaired(tmp_path):
    """A line cut off by a kill is skipped on reading, and the next append starts on a fresh line."""
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(_rec("i0", "a", 1.0)) + "\n" + '{"key": "s/i1|a|seed=0|T')
    assert [r["instance"] for r in bench.read_results(path)] == ["i0"]
    bench.append_record(path, _rec("i2", "a", 3.0))
    assert [r["instance"] for r in bench.read_results(path)] == ["i0", "i2"]


def test_bad_usage_exits_2(tmp_path):
    """Unknown solvers and missing suites are one-line usage errors (exit 2)."""
    res = _bench(str(TINY / "tiny-01-wh-t3a1.json"), "--solvers", "nosuch", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "nosuch" in res.stderr and "Traceback" not in res.stderr
    res = _bench(str(tmp_path / "missing"), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "no such file" in res.stderr


def test_time_limit_sweep_builds_one_cell_per_budget():
    """`--time-limit 1,10 --time-limit 30` gives every cell at each budget, with distinct resume keys."""
    from hybrid_sched.cli import build_parser

    args = build_parser().parse_args(["bench", "s", "--time-limit", "1,10", "--time-limit", "30", "--out", "o"])
    assert args.time_limit == [[1.0, 10.0], [30.0]]
    cells = bench.build_grid([("s", "s/a.json"), ("s", "s/b.json")], ["rule", "ga"], range(2), [1.0, 10.0, 30.0])
    assert len(cells) == 2 * 2 * 2 * 3 == len({c.key for c in cells})
    assert cells[0].key == "s/a|rule|seed=0|T=1"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "s", "--time-limit", "1,0"])
