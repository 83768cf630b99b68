"""The evaluator against the spec's worked examples and an independent oracle.

1. Every figure of ``tests/data/spec_examples/*.expected.json`` (the three
   ``evaluated_orders`` and the optimum) is reproduced to relative 1e-9, with
   the same hard-constraint violations.
2. :func:`oracle` below is a second, separately written reading of spec
   sections 3-4 (its own shortest paths: Floyd-Warshall on graphs, BFS on
   grids, straight lines on euclidean maps). On random instances of every map
   form (hypothesis strategies building instance dicts directly) it must
   agree with :func:`hybrid_sched.evaluator.evaluate` figure by figure.
3. ``parse_instance(instance_to_dict(x)) == x`` on random instances.
"""

from __future__ import annotations

import json
import math
from collections import deque
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import HARD_TOLERANCE, evaluate, routes_from_ids
from hybrid_sched.instance import instance_to_dict, load_instance, parse_instance
from hybrid_sched.schema import METRIC_NAMES

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"  # origin: tests/data/README.md
EXPECTED_FILES = sorted(EXAMPLES.glob("ex-*.expected.json"))
REL = 1e-9

SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _close(got, want, rel=REL) -> bool:
    if got is None or want is None:
        return got is None and want is None
    return math.isclose(got, want, rel_tol=rel, abs_tol=rel)


def _assert_metrics(got: dict, want: dict, where: str) -> None:
    assert set(got) == set(METRIC_NAMES)
    for name in METRIC_NAMES:
        assert _close(got[name], want[name]), f"{where}: {name} = {got[name]!r}, expected {want[name]!r}"


def _violation_keys(violations) -> list[tuple]:
    """Violations as (constraint, task id or rounded amount), order-free."""
    out = []
    for v in violations:
        out.append((v.constraint, v.task if v.task is not None else round(v.amount, 6)))
    return sorted(out, key=repr)


def _expected_violation_keys(pairs) -> list[tuple]:
    out = []
    for constraint, x in pairs:
        out.append((constraint, x if isinstance(x, str) else round(float(x), 6)))
    return sorted(out, key=repr)


# --- 1. the spec's worked examples ---------------------------------------------------------------


@pytest.mark.parametrize("expected_path", EXPECTED_FILES, ids=lambda p: p.name.split(".")[0])
def test_examples_evaluated_orders(expected_path):
    """Every figure and violation of each evaluated order, to relative 1e-9."""
    expected = json.loads(expected_path.read_text())
    ci = load_instance(EXAMPLES / f"{expected['instance']}.json")
    assert expected["evaluated_orders"]
    for k, case in enumerate(expected["evaluated_orders"]):
        ev = evaluate(ci, routes_from_ids(ci, case["routes"]))
        _assert_metrics(ev.metrics, case["metrics"], f"{expected['instance']} order {k}")
        assert _violation_keys(ev.violations) == _expected_violation_keys(case["violations"])
        assert ev.is_valid == (not case["violations"])


@pytest.mark.parametrize("expected_path", EXPECTED_FILES, ids=lambda p: p.name.split(".")[0])
def test_examples_optimum(expected_path):
    """The optimum's routes give the optimal objective and metrics, with no violation."""
    expected = json.loads(expected_path.read_text())
    if expected["optimal_routes"] is None:
        assert expected["optimal_objective"] is None  # infeasible examples: checked by the solver tests
        return
    ci = load_instance(EXAMPLES / f"{expected['instance']}.json")
    ev = evaluate(ci, routes_from_ids(ci, expected["optimal_routes"]))
    assert ev.is_valid
    assert _close(ev.objective, expected["optimal_objective"])
    _assert_metrics(ev.metrics, expected["optimal_metrics"], f"{expected['instance']} optimum")


# --- 2. an independent oracle of spec sections 3-4 ------------------------------------------------

UNIT_S = {"s": 1.0, "min": 60.0, "h": 3600.0}


def _oracle_distances(doc: dict) -> dict[str, dict[str, float]]:
    """All-pairs shortest distances between every node id, written from the spec alone."""
    m = doc["map"]
    if "grid" in m:
        rows = m["grid"]
        cells = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "."]
        out = {}
        for r0, c0 in cells:
            seen = {(r0, c0): 0}
            queue = deque([(r0, c0)])
            while queue:
                r, c = queue.popleft()
                for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                    if 0 <= rr < len(rows) and 0 <= cc < len(rows[0]) and rows[rr][cc] == "." \
                            and (rr, cc) not in seen:
                        seen[(rr, cc)] = seen[(r, c)] + 1
                        queue.append((rr, cc))
            out[f"r{r0}c{c0}"] = {f"r{r}c{c}": float(d) for (r, c), d in seen.items()}
        return out
    xy = {n["id"]: (n["x"], n["y"]) for n in m["nodes"]}
    ids = list(xy)
    if m.get("metric") == "euclidean":
        return {a: {b: math.hypot(xy[a][0] - xy[b][0], xy[a][1] - xy[b][1]) for b in ids} for a in ids}
    d = {a: {b: (0.0 if a == b else math.inf) for b in ids} for a in ids}
    for e in m["edges"]:
        u, v = e["from"], e["to"]
        length = e.get("length")
        if length is None:
            length = math.hypot(xy[u][0] - xy[v][0], xy[u][1] - xy[v][1])
        pairs = [(u, v), (v, u)] if e.get("bidirectional", True) else [(u, v)]
        for a, b in pairs:
            if a != b:
                d[a][b] = min(d[a][b], length)
    for k in ids:  # Floyd-Warshall
        for i in ids:
            dik = d[i][k]
            if dik == math.inf:
                continue
            for j in ids:
                d[i][j] = min(d[i][j], dik + d[k][j])
    return d


def _exact_ratio(num: Fraction, den: Fraction, zero):
    """``num / den`` in exact rationals, rounded once to a float; ``zero`` when ``den`` is 0.

    Float division would be wrong at the edges the format allows: ``T_avg`` and
    ``T_max`` converted to hours underflow to 0 for a subnormal ``available_at``
    (5e-324), and the rate then overflows. A ratio beyond the largest float is
    not a number the solution file can hold (JSON has no Infinity): ``None``.
    """
    if den == 0:
        return zero
    try:
        return float(Fraction(num) / Fraction(den))
    except OverflowError:
        return None


def oracle(doc: dict, orders: list[list[str]]) -> dict:
    """Spec sections 3-4 for task-id orders per AGV: times, figures, violations."""
    dist = _oracle_distances(doc)
    tasks = {t["id"]: t for t in doc["tasks"]}
    obj = doc.get("objective", {})
    w_make = obj.get("makespan", 1.0)
    w_comp = obj.get("mean_completion", 0.0)
    w_dist = obj.get("distance", 0.0)
    alpha = obj.get("tardiness", {}).get("alpha", 1.0)
    k = obj.get("tardiness", {}).get("k", 1.0)
    con = doc.get("constraints", {})
    zeta = con.get("zeta", 1.5)
    balance = con.get("balance", "soft")
    deadlines = con.get("deadlines", "soft")
    back_home = con.get("return_to_start", False)
    mu = con.get("penalty", {}).get("mu", 100.0)
    pa = con.get("penalty", {}).get("a", 1.0)
    pb = con.get("penalty", {}).get("b", 1.0)

    times, finish, travelled = {}, [], []
    for agv, order in zip(doc["agvs"], orders):
        speed = agv.get("speed", 1.0)
        done = agv.get("available_at", 0.0)
        here = agv["start"]
        length = 0.0
        for tid in order:
            t = tasks[tid]
            arrive = done + dist[here][t["pickup"]] / speed
            p_start = max(arrive, t.get("release", 0.0))
            p_end = p_start + t.get("pickup_service", 0.0)
            d_start = p_end + dist[t["pickup"]][t["delivery"]] / speed
            done = d_start + t.get("delivery_service", 0.0)
            length += dist[here][t["pickup"]] + dist[t["pickup"]][t["delivery"]]
            times[tid] = (p_start, p_end, d_start, done)
            here = t["delivery"]
        if order and back_home:
            done += dist[here][agv["start"]] / speed
            length += dist[here][agv["start"]]
        finish.append(done)
        travelled.append(length)

    n_agvs = len(doc["agvs"])
    served = [tid for tid in tasks if tid in times]
    unserved = [tid for tid in tasks if tid not in times]
    t_max = max(finish)
    t_avg = sum(finish) / n_agvs
    tard = {}
    for tid, t in tasks.items():
        due = t.get("due")
        tard[tid] = max(0.0, times[tid][3] - due) if (tid in times and due is not None) else 0.0
    j_pen = 0.0 if deadlines == "off" else sum(alpha * tasks[tid].get("weight", 1.0) * x**k
                                               for tid, x in tard.items())
    mean_completion = sum(times[tid][3] for tid in served) / len(served) if served else 0.0
    total_dist = sum(travelled)

    p = 0.0
    g = t_max - zeta * t_avg
    if balance == "soft":
        p += max(0.0, g) ** pa
    for agv, length in zip(doc["agvs"], travelled):
        if agv.get("max_distance") is not None:
            p += max(0.0, length - agv["max_distance"]) ** pa
    p += abs(len(unserved)) ** pb if unserved else 0.0

    violations = []
    if balance == "hard" and g > HARD_TOLERANCE * max(1.0, t_max):
        violations.append(("balance", round(g, 6)))
    if deadlines == "hard":
        for tid, x in tard.items():
            if x > 0 and x > HARD_TOLERANCE * max(1.0, tasks[tid]["due"]):
                violations.append(("deadline", tid))
    violations += [("assignment", tid) for tid in unserved]

    metrics = {
        "makespan": t_max,
        "mean_agv_completion": t_avg,
        "balance_ratio": _exact_ratio(n_agvs * Fraction(t_max), sum(map(Fraction, finish)), zero=1.0),
        "mean_completion": mean_completion,
        "mean_tardiness": sum(tard.values()) / len(tasks),
        "tardiness_penalty": j_pen,
        "distance": total_dist,
        "penalty": p,
        "objective": w_make * t_max + w_comp * mean_completion + w_dist * total_dist + j_pen + mu * p,
        "throughput_per_hour": _exact_ratio(3600 * len(served),
                                            Fraction(t_max) * Fraction(UNIT_S[doc.get("time_unit", "s")]), zero=None),
    }
    return {"times": times, "finish": finish, "distance": travelled, "metrics": metrics,
            "violations": sorted(violations, key=repr)}


# --- random instance dicts of every map form (hypothesis) --------------------------------------------

_num = st.floats(min_value=0.0, max_value=40.0, allow_nan=False, allow_infinity=False)
_pos = st.floats(min_value=0.05, max_value=40.0, allow_nan=False, allow_infinity=False)
_ge1 = st.floats(min_value=1.0, max_value=3.0, allow_nan=False, allow_infinity=False)


@st.composite
def _graph_map(draw):
    coords = draw(st.lists(st.tuples(st.integers(0, 12), st.integers(0, 12)), min_size=2, max_size=8,
                           unique=True))
    ids = [f"n{i}" for i in range(len(coords))]
    nodes = [{"id": i, "x": x * 0.5, "y": y * 0.5} for i, (x, y) in zip(ids, coords)]
    edges = []
    order = draw(st.permutations(ids))
    # A directed cycle through every node keeps the map strongly connected ...
    for a, b in zip(order, order[1:] + order[:1]):
        e = {"from": a, "to": b, "bidirectional": draw(st.booleans())}
        if draw(st.booleans()):
            e["length"] = draw(_pos)
        edges.append(e)
    # ... and extra edges (one-way, parallel, self-loops, shortcuts) make the paths interesting.
    for _ in range(draw(st.integers(0, 8))):
        a, b = draw(st.sampled_from(ids)), draw(st.sampled_from(ids))
        e = {"from": a, "to": b, "bidirectional": draw(st.booleans())}
        if a == b or draw(st.booleans()):
            e["length"] = draw(_pos)
        edges.append(e)
    return {"nodes": nodes, "edges": edges}, ids


@st.composite
def _grid_map(draw):
    h, w = draw(st.integers(1, 6)), draw(st.integers(2, 7))
    rows = ["".join(draw(st.sampled_from(".....@")) for _ in range(w)) for _ in range(h)]
    free = [(r, c) for r in range(h) for c in range(w) if rows[r][c] == "."]
    if not free:
        rows[0] = "." + rows[0][1:]
        free = [(0, 0)]
    # Key nodes must be mutually reachable: take the component of one free cell.
    start = draw(st.sampled_from(free))
    comp, queue = {start}, deque([start])
    while queue:
        r, c = queue.popleft()
        for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= rr < h and 0 <= cc < w and rows[rr][cc] == "." and (rr, cc) not in comp:
                comp.add((rr, cc))
                queue.append((rr, cc))
    return {"grid": rows}, [f"r{r}c{c}" for r, c in sorted(comp)]


@st.composite
def _euclid_map(draw):
    coords = draw(st.lists(st.tuples(_num, _num), min_size=1, max_size=7))
    ids = [f"p{i}" for i in range(len(coords))]
    return {"metric": "euclidean", "nodes": [{"id": i, "x": x, "y": y} for i, (x, y) in zip(ids, coords)]}, ids


def _maybe(draw, strategy):
    """Draw a value, or None meaning 'leave the key out' (the defaults are part of the contract)."""
    return draw(strategy) if draw(st.booleans()) else None


@st.composite
def instance_docs(draw, kind: str | None = None):
    """A valid instance dict: any map form, defaults omitted or explicit, every mode."""
    kind = kind or draw(st.sampled_from(["graph", "grid", "euclidean"]))
    mp, keys = draw({"graph": _graph_map(), "grid": _grid_map(), "euclidean": _euclid_map()}[kind])
    agvs = []
    for i in range(draw(st.integers(1, 3))):
        a = {"id": f"agv{i}", "start": draw(st.sampled_from(keys))}
        for field, strat in (("speed", _pos), ("available_at", _num), ("max_distance", _pos)):
            v = _maybe(draw, strat)
            if v is not None:
                a[field] = v
        agvs.append(a)
    tasks = []
    for i in range(draw(st.integers(1, 5))):
        t = {"id": f"t{i}", "pickup": draw(st.sampled_from(keys)), "delivery": draw(st.sampled_from(keys))}
        for field, strat in (("release", _num), ("pickup_service", _num), ("delivery_service", _num),
                             ("weight", _pos)):
            v = _maybe(draw, strat)
            if v is not None:
                t[field] = v
        if draw(st.booleans()):
            t["due"] = t.get("release", 0.0) + draw(_num)
        elif draw(st.booleans()):
            t["due"] = None
        tasks.append(t)
    doc = {"format": "hybrid-sched/instance@1", "name": f"random-{kind}", "map": mp, "agvs": agvs,
           "tasks": tasks}
    if draw(st.booleans()):
        doc["time_unit"] = draw(st.sampled_from(["s", "min", "h"]))
    if draw(st.booleans()):
        doc["objective"] = {"makespan": draw(_num), "mean_completion": draw(_num), "distance": draw(_num),
                            "tardiness": {"alpha": draw(_num), "k": draw(_ge1)}}
    if draw(st.booleans()):
        modes = st.sampled_from(["hard", "soft", "off"])
        doc["constraints"] = {"zeta": draw(_ge1), "balance": draw(modes), "deadlines": draw(modes),
                              "return_to_start": draw(st.booleans()),
                              "penalty": {"mu": draw(_num), "a": draw(_ge1), "b": draw(_ge1)}}
    return doc


@st.composite
def doc_and_orders(draw, kind: str | None = None, partial: bool = False):
    """An instance dict and task-id orders per AGV (every task served unless ``partial``)."""
    doc = draw(instance_docs(kind))
    ids = draw(st.permutations([t["id"] for t in doc["tasks"]]))
    if partial:
        ids = ids[: draw(st.integers(0, len(ids)))]
    owner = [draw(st.integers(0, len(doc["agvs"]) - 1)) for _ in ids]
    orders = [[tid for tid, a in zip(ids, owner) if a == agv] for agv in range(len(doc["agvs"]))]
    return doc, orders


# --- pinned examples: the edges of the legal range (checked on every run, before the drawn ones) ------


def _pinned(name: str, agvs: list[dict], tasks: list[dict], orders: list[list[str]], **extra) -> tuple:
    """A euclidean instance dict on the 1 x 1 square (p0 .. p3) and its task-id orders."""
    nodes = [{"id": f"p{i}", "x": float(i % 2), "y": float(i // 2)} for i in range(4)]
    doc = {"format": "hybrid-sched/instance@1", "name": name, "map": {"metric": "euclidean", "nodes": nodes},
           "agvs": agvs, "tasks": tasks, **extra}
    return doc, orders


# The draw that made the old oracle fail in about 2 of 3 runs: available_at = 5e-324 (the smallest
# subnormal) and nothing to travel, so T_max = 5e-324 and T_max in hours underflows to 0.
SUBNORMAL_MAKESPAN = _pinned("subnormal-makespan", [{"id": "a", "start": "p0", "available_at": 5e-324}],
                             [{"id": "t0", "pickup": "p0", "delivery": "p0"}], [["t0"]])
SUBNORMAL_IDLE = _pinned("subnormal-idle", [{"id": "a", "start": "p0", "available_at": 5e-324}],
                         [{"id": "t0", "pickup": "p0", "delivery": "p1"}], [[]])
# T_avg = 5e-324 / 3 underflows to 0 while T_max does not: T_max / T_avg is 3, not a division by 0.
SUBNORMAL_AVERAGE = _pinned("subnormal-average",
                            [{"id": "a", "start": "p0", "available_at": 5e-324}, {"id": "b", "start": "p1"},
                             {"id": "c", "start": "p2"}],
                            [{"id": "t0", "pickup": "p0", "delivery": "p0"}], [["t0"], [], []],
                            time_unit="min")
# Every number at the top of the legal range (schema.MAX_MAGNITUDE, MIN_SPEED): huge times, tiny rates.
LARGE_VALUES = _pinned("large-values",
                       [{"id": "slow", "start": "p0", "speed": 1e-6, "available_at": 1e9, "max_distance": 1.0},
                        {"id": "fast", "start": "p3", "speed": 1e9, "available_at": 1e9}],
                       [{"id": f"t{j}", "pickup": f"p{j}", "delivery": f"p{3 - j}", "release": 1e9, "due": 1e9,
                         "pickup_service": 1e9, "delivery_service": 1e9, "weight": 1e9} for j in range(3)],
                       [["t0", "t1"], ["t2"]], time_unit="h",
                       objective={"makespan": 1e9, "mean_completion": 1e9, "distance": 1e9,
                                  "tardiness": {"alpha": 1e9, "k": 3.0}},
                       constraints={"zeta": 1.0, "balance": "soft", "deadlines": "hard", "return_to_start": True,
                                    "penalty": {"mu": 1e9, "a": 2.0, "b": 2.0}})
FULL_EXAMPLES = {"euclidean": [SUBNORMAL_MAKESPAN, SUBNORMAL_AVERAGE, LARGE_VALUES]}
PARTIAL_EXAMPLES = [SUBNORMAL_MAKESPAN, SUBNORMAL_IDLE, SUBNORMAL_AVERAGE, LARGE_VALUES]


def _with_examples(test, cases):
    for case in cases:
        test = example(case)(test)
    return test


def _check_against_oracle(doc: dict, orders: list[list[str]]) -> None:
    ci = compile_instance(parse_instance(doc, "random"))
    ev = evaluate(ci, routes_from_ids(ci, orders))
    want = oracle(doc, orders)
    _assert_metrics(ev.metrics, want["metrics"], doc["name"])
    for j, t in enumerate(doc["tasks"]):
        got = (ev.pickup_start[j], ev.pickup_end[j], ev.delivery_start[j], ev.completion[j])
        if t["id"] in want["times"]:
            for g, w in zip(got, want["times"][t["id"]]):
                assert _close(float(g), w), (t["id"], got, want["times"][t["id"]])
        else:
            assert all(math.isnan(g) for g in got)
    for a in range(len(doc["agvs"])):
        assert _close(float(ev.agv_finish[a]), want["finish"][a])
        assert _close(float(ev.agv_distance[a]), want["distance"][a])
    assert _violation_keys(ev.violations) == want["violations"]


@pytest.mark.parametrize("kind", ["graph", "grid", "euclidean"])
def test_evaluator_matches_the_oracle_on_full_plans(kind):
    """Every figure, time and violation equals the independent oracle (every task served)."""

    @SETTINGS
    @given(doc_and_orders(kind))
    def check(case):
        _check_against_oracle(*case)

    _with_examples(check, FULL_EXAMPLES.get(kind, []))()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc_and_orders(partial=True))
@example(SUBNORMAL_MAKESPAN)
@example(SUBNORMAL_IDLE)
@example(SUBNORMAL_AVERAGE)
@example(LARGE_VALUES)
def test_evaluator_matches_the_oracle_on_partial_plans(case):
    """Unserved tasks: assignment penalty |h|^b, one 'assignment' violation each, NaN times."""
    _check_against_oracle(*case)


def test_oracle_distances_agree_with_the_compiled_matrix_on_a_one_way_graph():
    """A hand-made check of both sides: one-way edges make distances asymmetric."""
    doc = {
        "format": "hybrid-sched/instance@1", "name": "oneway",
        "map": {"nodes": [{"id": "A", "x": 0, "y": 0}, {"id": "B", "x": 3, "y": 4}, {"id": "C", "x": 6, "y": 0}],
                "edges": [{"from": "A", "to": "B", "bidirectional": False},
                          {"from": "B", "to": "C", "length": 2.0, "bidirectional": False},
                          {"from": "C", "to": "A", "length": 10.0, "bidirectional": False}]},
        "agvs": [{"id": "a", "start": "A"}],
        "tasks": [{"id": "t", "pickup": "C", "delivery": "B"}],
    }
    d = _oracle_distances(doc)
    assert (d["A"]["C"], d["C"]["B"], d["B"]["A"]) == (7.0, 15.0, 12.0)
    ci = compile_instance(parse_instance(doc))
    key = {k: i for i, k in enumerate(ci.key_nodes)}
    assert ci.dist[key["A"], key["C"]] == 7.0 and ci.dist[key["C"], key["B"]] == 15.0
    ev = evaluate(ci, [[0]])
    assert ev.metrics["makespan"] == 22.0 and ev.metrics["distance"] == 22.0


# --- 3. parse / write round trip -----------------------------------------------------------------------


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance_docs())
def test_parse_write_round_trip_is_the_identity(doc):
    """parse(to_dict(x)) == x, also through JSON text; to_dict is a fixed point."""
    inst = parse_instance(doc)
    written = instance_to_dict(inst)
    assert parse_instance(written) == inst
    assert parse_instance(json.loads(json.dumps(written, allow_nan=False))) == inst
    assert instance_to_dict(parse_instance(written)) == written


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc_and_orders(partial=True))
def test_written_solutions_pass_check_solution(case):
    """Any plan written by solution_to_dict (paths included) is consistent for check_solution.

    This holds the node paths (A* on graphs and grids) to the shortest distances of the
    compiled matrix on maps with one-way, parallel and self-loop edges.
    """
    from hybrid_sched.solution import build_solution, check_solution, solution_to_dict

    doc, orders = case
    ci = compile_instance(parse_instance(doc, "random"))
    sol = build_solution(ci, "test", routes_from_ids(ci, orders), "unknown")
    written = json.loads(json.dumps(solution_to_dict(ci, sol, paths=True), allow_nan=False))
    check = check_solution(ci, written, "random")
    assert check.problems == ()
    for route in written["routes"]:
        for entry in route["tasks"]:
            assert entry["path"][-1] == next(t["delivery"] for t in doc["tasks"] if t["id"] == entry["task"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc_and_orders(partial=True), st.randoms(use_true_random=False))
def test_relabelling_agvs_and_tasks_changes_no_figure(case, rnd):
    """Shuffling the AGV and task lists (and renaming the tasks) leaves every figure unchanged."""
    doc, orders = case
    ci = compile_instance(parse_instance(doc))
    base = evaluate(ci, routes_from_ids(ci, orders))

    shuffled = json.loads(json.dumps(doc))
    rename = {t["id"]: f"job-{k}" for k, t in enumerate(reversed(shuffled["tasks"]))}
    for t in shuffled["tasks"]:
        t["id"] = rename[t["id"]]
    rnd.shuffle(shuffled["tasks"])
    agv_order = list(range(len(doc["agvs"])))
    rnd.shuffle(agv_order)
    shuffled["agvs"] = [shuffled["agvs"][a] for a in agv_order]
    new_orders = [[rename[tid] for tid in orders[a]] for a in agv_order]
    ci2 = compile_instance(parse_instance(shuffled))
    other = evaluate(ci2, routes_from_ids(ci2, new_orders))
    _assert_metrics(other.metrics, base.metrics, "relabelled")
    assert sorted(v.constraint for v in other.violations) == sorted(v.constraint for v in base.violations)


def test_figures_stay_finite_at_the_extremes_the_format_allows():
    """Every number at its cap (schema.MAX_MAGNITUDE, MIN_SPEED, MAX_EXPONENT): all figures finite."""
    from hybrid_sched.schema import MAX_EXPONENT, MAX_MAGNITUDE, MIN_SPEED
    from hybrid_sched.solution import build_solution, solution_to_dict

    big = MAX_MAGNITUDE
    nodes = [{"id": f"n{i}", "x": (-big if i % 2 else big), "y": (big if i > 1 else -big)} for i in range(4)]
    doc = {
        "format": "hybrid-sched/instance@1", "name": "extremes", "time_unit": "h",
        "map": {"nodes": nodes, "edges": [{"from": f"n{i}", "to": f"n{i + 1}", "length": big} for i in range(3)]},
        "agvs": [{"id": "slow", "start": "n0", "speed": MIN_SPEED, "available_at": big, "max_distance": 1e-300},
                 {"id": "idle", "start": "n3", "speed": big}],
        "tasks": [{"id": f"t{j}", "pickup": f"n{3 - j}", "delivery": f"n{j}", "release": big, "due": big,
                   "pickup_service": big, "delivery_service": big, "weight": big} for j in range(4)],
        "objective": {"makespan": big, "mean_completion": big, "distance": big,
                      "tardiness": {"alpha": big, "k": MAX_EXPONENT}},
        "constraints": {"zeta": 1.0, "balance": "soft", "deadlines": "soft", "return_to_start": True,
                        "penalty": {"mu": big, "a": MAX_EXPONENT, "b": MAX_EXPONENT}},
    }
    ci = compile_instance(parse_instance(doc))
    for routes in ([[0, 1, 2], []], [[0, 1, 2, 3], []], [[3, 2, 1, 0], []]):
        ev = evaluate(ci, routes)
        for name, value in ev.metrics.items():
            assert value is None or math.isfinite(value), (name, value)
        assert ev.metrics["tardiness_penalty"] > 0 and ev.metrics["penalty"] > 0
        json.dumps(solution_to_dict(ci, build_solution(ci, "test", routes, "unknown")), allow_nan=False)
