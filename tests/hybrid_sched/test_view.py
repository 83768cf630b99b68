"""`hybrid-sched view`: a self-contained page whose data follow the checked solution (no browser here).

The page's behaviour in a real browser (play, pause, scrub, highlights, no network) is
tests/hybrid_sched/test_view_browser.py.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import pytest

from hybrid_sched.cli import main
from hybrid_sched.instance import load_instance
from hybrid_sched.view import _script_json, render_html, view_data

TINY = Path(__file__).resolve().parents[2] / "instances" / "tiny"
DATA = re.compile(r'<script id="data" type="application/json">(.*?)</script>', re.DOTALL)


@functools.cache
def _rule_text(name: str, paths: bool) -> str:
    """The rule solver's solution file of a tiny instance (made once per module: the tests only read it)."""
    from hybrid_sched.solution import solution_to_dict
    from solvers import Budget, get_solver

    ci = load_instance(TINY / f"{name}.json")
    sol = get_solver("rule").solve(ci, Budget(time_limit_s=30.0), seed=0)
    return json.dumps(solution_to_dict(ci, sol, paths=paths))


def _rule_doc(name: str, paths: bool = True) -> tuple:
    return load_instance(TINY / f"{name}.json"), json.loads(_rule_text(name, paths))


def _decode(agv: dict) -> list[tuple[int, float]]:
    """The page's waypoints ``[node, dt, ...]`` as (node, absolute time), as view.js decodes them."""
    w, t, out = agv["waypoints"], 0.0, []
    for k in range(0, len(w), 2):
        t += w[k + 1]
        out.append((w[k], t))
    return out


def _at(points: list[tuple[int, float]], t: float) -> set[int]:
    """Nodes the AGV is at, at time t (all waypoints at t, or the last one before it when it is not moving)."""
    exact = {n for n, tt in points if abs(tt - t) <= 1e-6}
    before = [(n, tt) for n, tt in points if tt <= t + 1e-6]
    after = [(n, tt) for n, tt in points if tt > t + 1e-6]
    if before and (not after or after[0][0] == before[-1][0]):
        exact.add(before[-1][0])
    return exact


def _node_number(ci, node: str) -> int:
    mp = ci.instance.map
    if mp.kind == "grid":
        r, c = node[1:].split("c")
        return int(r) * len(mp.grid[0]) + int(c)
    return [n.id for n in mp.nodes].index(node)


NAMES = ["tiny-02-wh-t4a2", "tiny-05-wh-t5a3-return", "tiny-14-graph-t4a2-oneway", "tiny-19-euclid-t4a2-k2"]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("paths", [True, False])
def test_ideal_waypoints_are_at_the_service_nodes_during_service(name, paths):
    """Without timed paths every AGV is at its task's pickup node from pickup_start to pickup_end and at the
    delivery node from delivery_start to completion; it starts at its start node at time 0."""
    ci, doc = _rule_doc(name, paths=paths)
    data = view_data(ci, doc)
    assert not data["meta"]["timed"] and data["conflicts"] == []
    assert ("per-task paths" if paths else "straight lines") in data["meta"]["notes"][0]
    for a, route in enumerate(doc["routes"]):
        points = _decode(data["agvs"][a])
        assert points[0] == (_node_number(ci, ci.instance.agvs[a].start), 0.0)
        times = [t for _n, t in points]
        assert times == sorted(times)
        for e in route["tasks"]:
            t = ci.instance.tasks[[x.id for x in ci.instance.tasks].index(e["task"])]
            for when in (e["pickup_start"], (e["pickup_start"] + e["pickup_end"]) / 2, e["pickup_end"]):
                assert _node_number(ci, t.pickup) in _at(points, when), (e["task"], when)
            for when in (e["delivery_start"], e["completion"]):
                assert _node_number(ci, t.delivery) in _at(points, when), (e["task"], when)
        if paths and ci.instance.map.kind != "euclidean":
            # consecutive different nodes are map neighbours: the AGV follows the file's paths
            g = ci.map_graph
            ids = {_node_number(ci, n.id): n.id for n in ci.instance.map.nodes}
            for (u, _), (v, _) in zip(points, points[1:]):
                assert u == v or g.edge_length(ids[u], ids[v]) is not None


def test_gantt_segments_cover_each_route_without_overlap():
    """The Gantt bars of an AGV follow each other in time and end at its last completion (or return)."""
    ci, doc = _rule_doc("tiny-05-wh-t5a3-return")
    data = view_data(ci, doc)
    for a, route in enumerate(doc["routes"]):
        segs = data["agvs"][a]["segments"]
        for s, n in zip(segs, segs[1:]):
            assert s[0] < s[1] <= n[0] + 1e-9
        if route["tasks"]:
            assert segs[-1][2] == data["meta"]["segment_kinds"].index("after")  # the return leg
            assert segs[-2][1] == pytest.approx(route["tasks"][-1]["completion"])


def test_late_tasks_carry_the_evaluators_tardiness():
    """A task is late on the page exactly when the evaluator gives it tardiness > 0."""
    from hybrid_sched.solution import check_solution

    ci, doc_rule = _rule_doc("tiny-02-wh-t4a2")
    ev = check_solution(ci, doc_rule).evaluation
    data = view_data(ci, doc_rule)
    assert [t["tardiness"] for t in data["tasks"]] == pytest.approx([float(x) for x in ev.tardiness], abs=1e-6)
    assert any(t["tardiness"] > 0 for t in data["tasks"])  # the rule plan of tiny-02 is late somewhere


@pytest.mark.parametrize("name", NAMES)
def test_page_is_self_contained(name):
    """The page refers to nothing outside itself: no URL, no link or image element, no fetch; a CSP forbids
    any load; the inline data is the view data."""
    ci, doc = _rule_doc(name)
    data = view_data(ci, doc)
    page = render_html(data)
    assert page.startswith("<!DOCTYPE html>")
    assert "default-src 'none'" in page
    code = DATA.sub("", page)  # the data may hold any task id; the markup and code may not load anything
    for needle in ("http:", "https:", "//cdn", "<link", "<img", "<iframe", "@import", "url(", "fetch(",
                   "XMLHttpRequest", "WebSocket", "import(", "src=", "/*__"):
        assert needle not in code, needle
    assert json.loads(DATA.search(page).group(1)) == json.loads(json.dumps(data))


def test_inline_json_cannot_end_the_script():
    """Text in ids (any string is allowed) cannot close the data script or open a comment."""
    text = _script_json({"id": "</script><script>alert(1)</script><!-- & \u2028"})
    assert "<" not in text and ">" not in text and "\u2028" not in text
    assert json.loads(text)["id"] == "</script><script>alert(1)</script><!-- & \u2028"


def test_cli_view_writes_the_page(tmp_path, capsys):
    """`hybrid-sched view SOLUTION --instance INSTANCE --output FILE` writes the page and says where."""
    ci, doc = _rule_doc("tiny-14-graph-t4a2-oneway")
    sol = tmp_path / "s.json"
    sol.write_text(json.dumps(doc))
    out = tmp_path / "v.html"
    capsys.readouterr()
    assert main(["view", str(sol), "--instance", str(TINY / "tiny-14-graph-t4a2-oneway.json"),
                 "--output", str(out)]) == 0
    assert f"view written to {out}" in capsys.readouterr().err
    assert "hsView" in out.read_text()
    assert main(["view", str(sol), "-i", str(TINY / "tiny-14-graph-t4a2-oneway.json")]) == 0  # default name
    assert sol.with_suffix(".html").exists()


def test_cli_view_refuses_an_inconsistent_file(tmp_path, capsys):
    """A completion that is not the evaluator's: exit 2, one line naming the field, no page."""
    ci, doc = _rule_doc("tiny-02-wh-t4a2")
    doc["routes"][0]["tasks"][0]["completion"] += 5.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "v.html"
    capsys.readouterr()
    assert main(["view", str(bad), "-i", str(TINY / "tiny-02-wh-t4a2.json"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "completion" in err and "bad.json" in err
    assert not out.exists()
    missing_folder = tmp_path / "no" / "v.html"
    assert main(["view", str(bad), "-i", str(TINY / "tiny-02-wh-t4a2.json"), "-o", str(missing_folder)]) == 2
    assert "--output" in capsys.readouterr().err


def test_timed_waypoints_are_the_timed_path(crafted_conflict):
    """With timed paths the page's waypoints are the stays: an arrival and, after a wait, a departure each."""
    c = crafted_conflict
    data = view_data(c.ci, c.doc)
    assert data["meta"]["timed"] and "timed paths" in data["meta"]["notes"][0]
    for agv, route in zip(data["agvs"], c.doc["routes"]):
        want = []
        for node, arrive, depart in route["timed_path"]:
            want.append((_node_number(c.ci, node), arrive))
            if depart is not None and depart != arrive:
                want.append((_node_number(c.ci, node), depart))
        assert _decode(agv) == [(n, pytest.approx(t)) for n, t in want]


def test_conflicts_and_late_tasks_of_a_crafted_solution(crafted_conflict):
    """The crafted file's node conflict (agv0/agv1 at r2c2, time 3) and head-on conflict (agv2/agv3 on
    r0c0-r0c1 over (0, 1)) are on the page with both AGVs, the place and a window inside both intervals;
    t1 (due 4, completion 6) is the one late task."""
    c = crafted_conflict
    data = view_data(c.ci, c.doc)
    by_kind = {x["kind"]: x for x in data["conflicts"]}
    assert sorted(by_kind) == ["head-on", "node"]
    node = by_kind["node"]
    assert node["agvs"] == [0, 1] and node["label"] == "r2c2" and node["node"] == _node_number(c.ci, "r2c2")
    assert node["times"] == [[3, 3], [3, 3]] and node["window"][0] == 3 and node["window"][1] == 4  # + clearance
    head_on = by_kind["head-on"]
    assert head_on["agvs"] == [2, 3] and head_on["window"] == [0, 1]
    assert sorted(head_on["edge"]) == sorted([_node_number(c.ci, "r0c0"), _node_number(c.ci, "r0c1")])
    assert [(t["id"], t["tardiness"]) for t in data["tasks"] if t["tardiness"] > 0] == [("t1", 2)]
    assert data["meta"]["metrics"]["conflicts"] == 2
    # the Gantt rows: agv0 waits through its pickup stay only as service (no wait bar), moves loaded after it
    kinds = data["meta"]["segment_kinds"]
    segs = [(s, e, kinds[k]) for s, e, k, _j in data["agvs"][0]["segments"]]
    assert segs == [(0, 1, "empty"), (1, 2, "pickup"), (2, 5, "loaded"), (5, 6, "delivery")]
