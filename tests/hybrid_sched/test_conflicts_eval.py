"""Conflicts and the figures of executed plans (conflicts.md sections 2-4), held against an outside checker.

``tests/conflict_checker.py`` recomputes everything from the two JSON files
with its own code; the hand-made files of ``tests/data/conflicts/`` (one per
conflict kind, a collision-free one, one breaking a timed-path rule) carry
their expected reports in ``expected.json``, worked out by hand.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_sched import cli
from hybrid_sched.compiled import compile_instance
from hybrid_sched.errors import SolverBugError
from hybrid_sched.evaluator import evaluate, evaluate_executed
from hybrid_sched.instance import load_instance, parse_instance
from hybrid_sched.solution import build_solution, check_solution, solution_to_dict
from hybrid_sched.timed import Execution, Stay, TaskTimes, find_conflicts, path_problems

TESTS = Path(__file__).resolve().parents[1]
DATA = TESTS / "data" / "conflicts"


def _checker_module():
    """tests/conflict_checker.py, loaded by path (the tests run with --import-mode=importlib, no sys.path entry)."""
    name = "conflict_checker"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, TESTS / "conflict_checker.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_checker = _checker_module()
outside_check, outside_conflicts, outside_figures = _checker.check, _checker.conflicts, _checker.figures
EXPECTED = json.loads((DATA / "expected.json").read_text())


def _load(name: str) -> dict:
    return json.loads((DATA / name).read_text())


def _as_tuples(reports: list[dict]) -> list[tuple]:
    """expected.json's conflicts in the outside checker's tuple form."""
    out = []
    for c in reports:
        place = c["node"] if c["kind"] == "node" else tuple(c["edge"])
        out.append((c["kind"], tuple(c["agvs"]), place, tuple(tuple(t) for t in c["times"])))
    return sorted(out)


def _project_tuples(conflicts) -> list[tuple]:
    return sorted((c.kind, c.agvs, c.node if c.kind == "node" else c.edge, c.times) for c in conflicts)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_hand_made_files_report_the_expected_conflicts(name):
    """Project and outside checker both find exactly the hand-worked conflicts (pair, place, times)."""
    exp = EXPECTED[name]
    inst, sol = _load(exp["instance"]), _load(name)
    want = _as_tuples(exp["conflicts"])
    assert sorted(outside_conflicts(inst, sol)) == want
    check = check_solution(load_instance(DATA / exp["instance"]), sol, name)
    assert _project_tuples(check.evaluation.conflicts) == want
    assert (not check.problems) == exp["consistent"], check.problems
    assert (not outside_check(inst, sol)) == exp["consistent"], outside_check(inst, sol)
    if "problem" in exp:
        assert any(exp["problem"] in p for p in check.problems), check.problems


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_figure_equals_the_outside_checker(name):
    """The evaluator's figures of each hand-made file (broken-rule files aside) equal the checker's."""
    exp = EXPECTED[name]
    if "problem" in exp:
        return  # a run that breaks section 2 has no agreed length
    inst, sol = _load(exp["instance"]), _load(name)
    ev = check_solution(load_instance(DATA / exp["instance"]), sol, name).evaluation
    want = outside_figures(inst, sol)
    assert set(ev.metrics) == set(want)
    for key, value in want.items():
        assert ev.metrics[key] == pytest.approx(value, rel=1e-9), key


def test_collision_free_file_figures_by_hand():
    """cross-free: B waits 1 at its start; the balance is the earliest timetable's (T = 2, 2), not 2, 3."""
    ci = load_instance(DATA / "cross.instance.json")
    check = check_solution(ci, _load("cross-free.solution.json"))
    assert check.problems == ()
    m = check.evaluation.metrics
    assert (m["makespan"], m["mean_agv_completion"], m["balance_ratio"]) == (3.0, 2.5, 1.0)
    assert (m["distance"], m["objective"], m["conflicts"], m["execution_delay"]) == (4.0, 3.0, 0, 1.0)


def test_evaluate_names_the_pair_place_and_times_of_a_deliberate_conflict(capsys, tmp_path):
    """hybrid-sched evaluate on a file claiming 'feasible' with a node conflict: exit 2, the conflict named first."""
    out = tmp_path / "report.json"
    rc = cli.main(["evaluate", str(DATA / "cross.instance.json"), str(DATA / "cross-node.solution.json"),
                   "--output", str(out)])
    lines = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(lines) == 1
    assert "node conflict of A [1, 1] and B [1, 1] at node r1c1" in lines[0]
    report = json.loads(out.read_text())
    conflict = [v for v in report["violations"] if v["constraint"] == "conflict"]
    assert conflict == [{"constraint": "conflict", "amount": 1.0, "task": None, "agv": "A", "kind": "node",
                         "agvs": ["A", "B"], "node": "r1c1", "edge": None, "times": [[1.0, 1.0], [1.0, 1.0]]}]


@pytest.mark.parametrize("name, text", [
    ("corridor-headon.solution.json", "head-on conflict of A [1, 2] and B [1, 2] at edge r0c1->r0c2"),
    ("lanes-overtaking.solution.json", "overtaking conflict of A [0, 2] and B [0.5, 1.5] at edge P->Q"),
    ("cross-clearance.solution.json", "node conflict of A [1, 1] and B [2, 2] at node r1c1"),
])
def test_evaluate_names_edge_conflicts_and_clearance(capsys, name, text):
    """Each conflict kind's one-line message names both AGVs, the edge as A runs it, and the times."""
    rc = cli.main(["evaluate", str(DATA / EXPECTED[name]["instance"]), str(DATA / name)])
    lines = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(lines) == 1 and text in lines[0], lines


def test_an_honest_unknown_file_is_consistent(capsys):
    """Status 'unknown' listing its conflict: consistent (exit 0), breaking one hard constraint."""
    rc = cli.main(["evaluate", str(DATA / "cross.instance.json"), str(DATA / "cross-node-unknown.solution.json")])
    err = capsys.readouterr().err
    assert rc == 0 and "breaks 1 hard constraint" in err


# -- evaluate_executed and build_solution ------------------------------------------------------


def _cross():
    return load_instance(DATA / "cross.instance.json")


def _one_agv_does_all() -> Execution:
    """A serves tA then tB at the earliest times; idle B steps aside to r0c0 and parks (a parking move)."""
    return Execution(
        [[Stay("r1c0", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r1c2", 2.0, 2.0), Stay("r1c1", 3.0, 3.0),
          Stay("r2c1", 4.0, None)],
         [Stay("r0c1", 0.0, 5.0), Stay("r0c0", 6.0, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(3.0, 3.0, 4.0, 4.0)},
    )


def test_parking_moves_count_in_distance_not_in_finishing_times():
    """Distance: every edge run (B's parking step too); T_a of an AGV without tasks stays available_at."""
    ci = _cross()
    ev = evaluate_executed(ci, [(0, 1), ()], _one_agv_does_all())
    assert ev.is_valid and ev.metrics["conflicts"] == 0 and ev.metrics["execution_delay"] == 0.0
    assert ev.metrics["distance"] == evaluate(ci, [(0, 1), ()]).metrics["distance"] + 1.0
    assert list(ev.agv_finish) == [4.0, 0.0]


def test_optimal_claim_kept_only_at_the_conflict_free_bound():
    """'optimal' stays when the executed objective meets the bound, else 'feasible' with the bound."""
    ci = _cross()
    kept = build_solution(ci, "hand", [(0, 1), ()], "optimal", execution=_one_agv_does_all())
    earliest = evaluate(ci, [(0, 1), ()]).objective  # makespan 4 plus mu * the soft balance gap 4 - 1.5 * 2
    assert kept.status == "optimal" and kept.bound == kept.objective == earliest == 104.0
    free = Execution(
        [[Stay("r1c0", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r1c2", 2.0, None)],
         [Stay("r0c1", 0.0, 1.0), Stay("r1c1", 2.0, 2.0), Stay("r2c1", 3.0, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(2.0, 2.0, 3.0, 3.0)},
    )
    down = build_solution(ci, "hand", [(0,), (1,)], "optimal", execution=free)
    assert down.status == "feasible" and down.bound == 2.0 and down.objective == 3.0


def _colliding() -> Execution:
    return Execution(
        [[Stay("r1c0", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r1c2", 2.0, None)],
         [Stay("r0c1", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r2c1", 2.0, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(1.0, 1.0, 2.0, 2.0)},
    )


def test_a_conflict_makes_the_plan_unknown_with_its_violation():
    """No proof claimed and a conflict left: 'unknown', the violation names both AGVs, the node and the times."""
    ci = _cross()
    sol = build_solution(ci, "hand", [(0,), (1,)], None, execution=_colliding())
    assert sol.status == "unknown"
    (v,) = [v for v in sol.evaluation.violations if v.constraint == "conflict"]
    assert (v.kind, v.agvs, v.node, v.times) == ("node", ("A", "B"), "r1c1", ((1.0, 1.0), (1.0, 1.0)))
    doc = solution_to_dict(ci, sol)
    assert outside_check(_load("cross.instance.json"), json.loads(json.dumps(doc))) == []


def test_feasible_claim_for_a_colliding_execution_is_a_solver_bug():
    """A solver that executed its plan itself and calls a colliding execution 'feasible' is refused."""
    with pytest.raises(SolverBugError, match="conflict"):
        build_solution(_cross(), "hand", [(0,), (1,)], "feasible", execution=_colliding())


def test_execution_on_an_instance_without_conflicts_is_refused():
    """conflicts 'off' has no executed plans: an execution passed there is a caller's error."""
    doc = _load("cross.instance.json")
    doc["constraints"] = {}
    with pytest.raises(ValueError, match="conflicts is 'off'"):
        build_solution(compile_instance(parse_instance(doc)), "hand", [(0,), (1,)], None, execution=_colliding())


def test_one_way_edge_run_backwards_breaks_a_lane_rule():
    """Graph edges are lanes: a one-way edge may be run only from 'from' to 'to' (a timed-path rule)."""
    doc = _load("lanes.instance.json")
    doc["map"]["edges"][1]["bidirectional"] = False  # P -> Q only
    doc["map"]["edges"].append({"from": "R", "to": "P", "length": 3})
    doc["tasks"] = [{"id": "tA", "pickup": "Q", "delivery": "P"}, {"id": "tB", "pickup": "S", "delivery": "S"}]
    ci = compile_instance(parse_instance(doc))
    back = Execution([[Stay("P", 0.0, 0.0), Stay("Q", 2.0, 2.0), Stay("P", 4.0, None)], [Stay("S", 0.0, None)]],
                     {0: TaskTimes(2.0, 2.0, 4.0, 4.0), 1: TaskTimes(0.0, 0.0, 0.0, 0.0)})
    assert any("no map edge 'Q' -> 'P'" in p for p in path_problems(ci, [(0,), (1,)], back))
    ok = Execution([[Stay("P", 0.0, 0.0), Stay("Q", 2.0, 2.0), Stay("R", 3.0, 3.0), Stay("P", 6.0, None)],
                    [Stay("S", 0.0, None)]],
                   {0: TaskTimes(2.0, 2.0, 6.0, 6.0), 1: TaskTimes(0.0, 0.0, 0.0, 0.0)})
    assert path_problems(ci, [(0,), (1,)], ok) == []


def test_section_2_rules_each_named():
    """Start, available_at, edge, speed, parking, return_to_start, task times: each broken rule is named."""
    doc = _load("cross.instance.json")
    doc["agvs"][1]["available_at"] = 0.5
    doc["constraints"]["return_to_start"] = True
    ci = compile_instance(parse_instance(doc))
    ex = Execution(
        [[Stay("r1c1", 0.0, 0.0), Stay("r1c2", 1.0, 1.0), Stay("r0c0", 2.0, 2.5)],
         [Stay("r0c1", 0.0, 0.0), Stay("r1c1", 1.5, 1.5), Stay("r2c1", 2.5, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(1.0, 1.5, 2.5, 2.5)},
    )
    text = "\n".join(path_problems(ci, [(0,), (1,)], ex))
    for part in ["routes[0] (A).timed_path[0]: ['r1c1', 0, ...] must be at start 'r1c0'",
                 "routes[0] (A).timed_path[2]: no map edge 'r1c2' -> 'r0c0'",
                 "routes[0] (A).timed_path[2]: the last stay must have depart null",
                 "routes[0] (A).timed_path[2]: parks at 'r0c0'; return_to_start asks for 'r1c0'",
                 "routes[1] (B).timed_path[0]: depart 0 is before available_at 0.5",
                 "routes[1] (B).timed_path[1]: arrive 1.5 at 'r1c1', expected 1",
                 "routes[1] (B): task 'tB': pickup_end 1.5 != pickup_start + pickup_service 1",
                 "routes[0] (A): task 'tA': [pickup_start, pickup_end] = [1, 1] lies in no stay at pickup 'r1c1'",
                 "routes[1] (B): task 'tB': [pickup_start, pickup_end] = [1, 1.5] lies in no stay"]:
        assert part in text, (part, text)


# -- the sweep of find_conflicts against the checker's every-pair loops -------------------------

MAZE = {"format": "hybrid-sched/instance@1", "name": "walks", "map": {"grid": ["....", ".@..", "...."]},
        "agvs": [{"id": f"a{i}", "start": s} for i, s in enumerate(["r0c0", "r0c3", "r2c0", "r2c3"])],
        "tasks": [{"id": "t", "pickup": "r0c1", "delivery": "r0c1"}]}
LANES = {"format": "hybrid-sched/instance@1", "name": "walks",
         "map": {"nodes": [{"id": k, "x": float(i), "y": float(i % 2)} for i, k in enumerate("UVWXY")],
                 "edges": [{"from": "U", "to": "V", "length": 1.5}, {"from": "V", "to": "W", "length": 1.0},
                           {"from": "W", "to": "X"}, {"from": "X", "to": "U", "length": 2.0, "bidirectional": False},
                           {"from": "V", "to": "Y", "length": 0.5}, {"from": "Y", "to": "X", "length": 1.0}]},
         "agvs": [{"id": f"a{i}", "start": s} for i, s in enumerate("UWYX")],
         "tasks": [{"id": "t", "pickup": "V", "delivery": "V"}]}


@st.composite
def _walks(draw):
    """Random timed paths: 2-4 AGVs of speeds 0.5-2 that wait or step to a random lane, then park."""
    doc = copy.deepcopy(draw(st.sampled_from([MAZE, LANES])))
    doc["constraints"] = {"conflicts": "avoid", "clearance": draw(st.sampled_from([0.5, 1.0, 2.5]))}
    m = draw(st.integers(2, 4))
    doc["agvs"] = doc["agvs"][:m]
    for a in doc["agvs"]:
        a["speed"] = draw(st.sampled_from([0.5, 1.0, 2.0]))
    ci = compile_instance(parse_instance(doc))
    lanes = {}
    if ci.lanes is not None:
        for u, v in ci.lanes:
            lanes.setdefault(u, []).append(v)
    else:
        g = ci.map_graph
        for node in ci.instance.map.nodes:
            lanes[node.id] = [w.id for w in ci.instance.map.nodes if g.edge_length(node.id, w.id) is not None]
    paths = []
    for a in ci.instance.agvs:
        node, t, path = a.start, 0.0, []
        for _ in range(draw(st.integers(0, 6))):
            depart = t + draw(st.sampled_from([0.0, 0.5, 1.0, 2.0]))
            path.append(Stay(node, t, depart))
            nxt = draw(st.sampled_from(sorted(lanes[node])))
            t = depart + ci.lane_lengths(node, nxt)[0] / a.speed
            node = nxt
        path.append(Stay(node, t, None))
        paths.append(path)
    return doc, ci, paths


@settings(max_examples=150, deadline=None)
@given(_walks())
def test_find_conflicts_equals_every_pair_check(case):
    """On random walks of both map forms and every clearance, the sweep finds the checker's conflicts exactly."""
    doc, ci, paths = case
    sol = {"routes": [{"agv": a.id, "tasks": [], "timed_path": [s.to_list() for s in p]}
                      for a, p in zip(ci.instance.agvs, paths)]}
    want = sorted(outside_conflicts(doc, sol))
    got = find_conflicts(ci, paths)
    assert _project_tuples(got) == want
    assert all(c.agvs[0] != c.agvs[1] for c in got)
    assert all(math.isfinite(c.times[0][0]) for c in got)



def test_same_arrival_is_a_node_conflict_not_overtaking():
    """Two runs of P -> Q that reach Q together: neither reaches Q later, so only a node conflict at Q."""
    ci = load_instance(DATA / "lanes.instance.json")
    paths = [[Stay("P", 0.0, 0.0), Stay("Q", 2.0, None)],
             [Stay("S", 0.0, 0.5), Stay("P", 1.0, 1.0), Stay("Q", 2.0, 2.0), Stay("R", 2.5, None)]]
    assert [(c.kind, c.node, c.times) for c in find_conflicts(ci, paths)] == [("node", "Q", ((2.0, None), (2.0, 2.0)))]
    assert path_problems(ci, [(0,), (1,)], Execution(paths, {0: TaskTimes(0.0, 0.0, 2.0, 2.0),
                                                             1: TaskTimes(0.0, 0.0, 2.5, 2.5)})) == []


# -- every solver's schedule against the outside checker (the must-show of issue 11) -------------

GRIDS = [["......", ".@..@.", "......", ".@..@.", "......"], [".....", ".....", "..@..", ".....", "....."]]


@st.composite
def _avoid_instances(draw):
    """Small conflict-aware instances of both map forms, every clearance, speeds 0.5-2, one-way lanes on graphs."""
    if draw(st.booleans()):
        rows = draw(st.sampled_from(GRIDS))
        mp = {"grid": rows}
        free = [f"r{r}c{c}" for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "."]
    else:
        n = draw(st.integers(8, 10))
        nodes = [{"id": f"n{i}", "x": float(i % 4), "y": float(i // 4)} for i in range(n)]
        edges = [{"from": f"n{i}", "to": f"n{(i + 1) % n}", "length": draw(st.sampled_from([1.0, 1.5, 2.0]))}
                 for i in range(n)]
        edges += [{"from": "n0", "to": "n5", "length": 2.0}, {"from": "n2", "to": "n7"},
                  {"from": f"n{n - 2}", "to": "n3", "bidirectional": False}]
        mp = {"nodes": nodes, "edges": edges}
        free = [nd["id"] for nd in nodes]
    m = draw(st.integers(2, 3))
    starts = draw(st.lists(st.sampled_from(free), min_size=m, max_size=m, unique=True))
    num_tasks = draw(st.integers(2, 5))
    doc = {
        "format": "hybrid-sched/instance@1", "name": "random-avoid", "map": mp,
        "agvs": [{"id": f"a{i}", "start": s, "speed": draw(st.sampled_from([0.5, 1.0, 2.0]))}
                 for i, s in enumerate(starts)],
        "tasks": [{"id": f"t{j}", "pickup": draw(st.sampled_from(free)), "delivery": draw(st.sampled_from(free)),
                   "release": draw(st.sampled_from([0.0, 2.0, 5.0])),
                   "pickup_service": draw(st.sampled_from([0.0, 1.0])),
                   "due": draw(st.sampled_from([None, 10.0]))} for j in range(num_tasks)],
        "objective": {"makespan": 1.0, "mean_completion": 0.5, "distance": 0.1},
        "constraints": {"conflicts": "avoid", "clearance": draw(st.sampled_from([0.5, 1.0, 2.5])),
                        "return_to_start": draw(st.booleans())},
    }
    return doc, compile_instance(parse_instance(doc))


@settings(max_examples=25, deadline=None)
@given(_avoid_instances())
def test_every_solver_schedule_passes_the_outside_checker(case):
    """rule and ls with conflicts 'avoid': every file passes the outside checker, collision-free, figures equal."""
    from solvers.base import Budget
    from solvers.registry import get_solver

    doc, ci = case
    for name in ("rule", "ls"):
        sol = get_solver(name).solve(ci, Budget(time_limit_s=1.0, iterations=30, deterministic=True), 0)
        out = json.loads(json.dumps(solution_to_dict(ci, sol)))
        assert outside_check(doc, out) == [], name
        assert check_solution(ci, out).problems == (), name
        assert outside_conflicts(doc, out) == [] and out["metrics"]["conflicts"] == 0, (name, out["violations"])
        assert sol.status in ("feasible", "optimal"), name


AISLES = {
    "format": "hybrid-sched/instance@1", "name": "aisles",
    "map": {"grid": ["......", ".@..@.", "......", ".@..@.", "......"]},
    "agvs": [{"id": "A", "start": "r0c0"}, {"id": "B", "start": "r4c5", "speed": 2.0}, {"id": "C", "start": "r2c2"}],
    "tasks": [{"id": "t1", "pickup": "r1c2", "delivery": "r4c0"},
              {"id": "t2", "pickup": "r3c3", "delivery": "r0c5", "release": 2.0},
              {"id": "t3", "pickup": "r2c0", "delivery": "r2c5", "pickup_service": 1.0},
              {"id": "t4", "pickup": "r0c3", "delivery": "r4c2"}],
    "objective": {"makespan": 1.0, "mean_completion": 0.5, "distance": 0.1},
    "constraints": {"conflicts": "avoid", "clearance": 1.0},
}


def _registered() -> list[str]:
    from solvers.registry import available

    return available()


@pytest.mark.parametrize("name", _registered())
def test_every_registered_solver_passes_the_outside_checker(name):
    """Each solver of the registry on a conflict-aware grid: a collision-free file passing the checker and evaluate."""
    from solvers.base import Budget
    from solvers.registry import get_solver

    ci = compile_instance(parse_instance(AISLES))
    sol = get_solver(name).solve(ci, Budget(time_limit_s=0.5, deterministic=True), 0)
    out = json.loads(json.dumps(solution_to_dict(ci, sol)))
    assert all("timed_path" in r for r in out["routes"])
    assert outside_check(AISLES, out) == []
    assert check_solution(ci, out).problems == ()
    assert outside_conflicts(AISLES, out) == [] and out["metrics"]["conflicts"] == 0, out["violations"]
    assert sol.status in ("feasible", "optimal")


def test_every_term_of_the_objective_equals_the_outside_checker():
    """Due times, weights, k, range, return_to_start, objective weights, minutes: the executed figures agree."""
    doc = _load("cross.instance.json")
    doc["time_unit"] = "min"
    doc["agvs"][1]["max_distance"] = 3.0
    doc["tasks"][0].update(due=1.5, weight=2.0)
    doc["tasks"][1].update(due=2.0, delivery_service=0.5)
    doc["objective"] = {"makespan": 1.0, "mean_completion": 0.5, "distance": 0.25,
                        "tardiness": {"alpha": 3.0, "k": 2.0}}
    doc["constraints"].update(return_to_start=True, zeta=1.0)
    ci = compile_instance(parse_instance(doc))
    # B waits for A to clear the centre, delivers, goes back (r2c1 -> r1c1 -> r0c1) and parks at its start;
    # A waits at its delivery until B has left the centre, then returns through it
    ex = Execution(
        [[Stay("r1c0", 0.0, 0.0), Stay("r1c1", 1.0, 1.0), Stay("r1c2", 2.0, 4.5), Stay("r1c1", 5.5, 5.5),
          Stay("r1c0", 6.5, None)],
         [Stay("r0c1", 0.0, 1.0), Stay("r1c1", 2.0, 4.0), Stay("r2c1", 5.0, 5.5), Stay("r1c1", 6.5, 6.5),
          Stay("r0c1", 7.5, None)]],
        {0: TaskTimes(1.0, 1.0, 2.0, 2.0), 1: TaskTimes(4.0, 4.0, 5.0, 5.5)},
    )
    sol = build_solution(ci, "hand", [(0,), (1,)], None, execution=ex)
    out = json.loads(json.dumps(solution_to_dict(ci, sol)))
    assert outside_check(doc, out) == []
    assert sol.status == "feasible" and check_solution(ci, out).problems == ()
    want = outside_figures(doc, out)
    for key, value in want.items():
        assert out["metrics"][key] == pytest.approx(value, rel=1e-12), key
    # by hand: T = (6.5, 7.5); B ran 4 > 3 (range term 1); the earliest T = (4, 4.5) gives the balance term
    # 4.5 - 1.0 * 4.25 = 0.25 (not the executed 7.5 - 7)
    assert (out["metrics"]["makespan"], out["metrics"]["distance"], out["metrics"]["penalty"]) == (7.5, 8.0, 1.25)
    assert out["metrics"]["tardiness_penalty"] == 3.0 * 2.0 * 0.5**2 + 3.0 * 3.5**2
    assert out["metrics"]["throughput_per_hour"] == pytest.approx(2 * 60 / 7.5)
