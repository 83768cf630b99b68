"""`hybrid-sched plot`: a PNG for a checked solution, segments that add up, inconsistent files refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hybrid_sched.cli import main
from hybrid_sched.instance import load_instance
from hybrid_sched.plot import performance_ratios, plot_performance_profile, schedule_segments
from hybrid_sched.solution import check_solution

TINY = Path(__file__).resolve().parents[2] / "instances" / "tiny"
PNG = b"\x89PNG\r\n\x1a\n"


def _solve(name: str, tmp_path: Path, paths: bool = True) -> Path:
    """Brute-force solution file of an example (the solver called directly: `main(["solve"])` in-process
    would count the test session's time against its --time-limit)."""
    from hybrid_sched.solution import solution_to_dict
    from solvers import Budget, get_solver

    ci = load_instance(TINY / f"{name}.json")
    sol = get_solver("brute").solve(ci, Budget(time_limit_s=30.0), seed=0)
    assert sol.status == "optimal"
    out = tmp_path / f"{name}.solution.json"
    out.write_text(json.dumps(solution_to_dict(ci, sol, paths=paths)))
    return out


@pytest.mark.parametrize("name", ["tiny-02-wh-t4a2", "tiny-14-graph-t4a2-oneway", "tiny-19-euclid-t4a2-k2"])
def test_plot_writes_a_png_for_a_brute_solution(name, tmp_path):
    """A brute-force solution on each map form (grid, graph, euclidean) is drawn into a PNG."""
    sol = _solve(name, tmp_path)
    png = tmp_path / f"{name}.png"
    assert main(["plot", str(sol), "--instance", str(TINY / f"{name}.json"), "--output", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == PNG and len(data) > 10_000


def test_plot_without_paths_draws_straight_lines(tmp_path):
    """A solution file without `path` fields is still drawn (default output name: SOLUTION.png)."""
    sol = _solve("tiny-05-wh-t5a3-return", tmp_path, paths=False)
    assert main(["plot", str(sol), "-i", str(TINY / "tiny-05-wh-t5a3-return.json")]) == 0
    assert sol.with_suffix(".png").read_bytes()[:8] == PNG


def test_inconsistent_solution_is_refused(tmp_path, capsys):
    """A completion time that is not the earliest timetable's: exit 2, one line naming the field, no PNG."""
    sol = _solve("tiny-02-wh-t4a2", tmp_path)
    doc = json.loads(sol.read_text())
    doc["routes"][0]["tasks"][0]["completion"] += 5.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["plot", str(bad), "-i", str(TINY / "tiny-02-wh-t4a2.json"), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "routes[0].tasks[0].completion" in err and "refusing" in err
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("name", ["tiny-05-wh-t5a3-return", "tiny-08-wh-t4a2-speeds", "tiny-11-wh-t4a3-avail-storage",
                                  "tiny-17-graph-t5a3-return-speeds", "tiny-19-euclid-t4a2-k2"])
def test_segments_tile_each_agv_timeline(name, tmp_path):
    """Per AGV the segments run without gap or overlap from available_at to T_a; empty legs = dist / speed."""
    ci = load_instance(TINY / f"{name}.json")
    doc = json.loads(_solve(name, tmp_path).read_text())
    doc["_agv_finish"] = check_solution(ci, doc).evaluation.agv_finish.tolist()
    segs = schedule_segments(ci, doc)
    task_index = {t.id: j for j, t in enumerate(ci.instance.tasks)}
    for a, route in enumerate(doc["routes"]):
        agv = ci.instance.agvs[a]
        if not route["tasks"]:
            assert segs[a] == []
            continue
        t = agv.available_at
        for start, end, _kind, _tid in segs[a]:
            assert start == pytest.approx(t) and end > start
            t = end
        assert t == pytest.approx(doc["_agv_finish"][a])  # T_a, with the return leg when there is one
        assert (segs[a][-1][2] == "return") == (t > route["tasks"][-1]["completion"] + 1e-9)
        pos = int(ci.agv_start[a])
        empties = {tid: e - s for s, e, k, tid in segs[a] if k == "empty"}
        for entry in route["tasks"]:
            j = task_index[entry["task"]]
            want = ci.dist[pos, ci.pickup[j]] / agv.speed
            assert empties.get(entry["task"], 0.0) == pytest.approx(want, abs=1e-9)
            pos = int(ci.delivery[j])


def test_performance_ratios():
    """Ratios to the best solver per instance; a missing result is inf; unsolved instances are left out."""
    means = {"a": {"i0": 10.0, "i1": 20.0}, "b": {"i0": 15.0}}
    r = performance_ratios(means, ["i0", "i1", "i2"])
    assert r == {"a": [1.0, 1.0], "b": [1.5, math.inf]}


def test_performance_profile_png(tmp_path):
    """The profile plot is written as a PNG."""
    out = plot_performance_profile({"a": {"i0": 1.0}, "b": {"i0": 2.0}}, ["i0"], tmp_path / "p.png", title="t")
    assert out.read_bytes()[:8] == PNG
