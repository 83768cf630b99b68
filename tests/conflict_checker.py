"""An outside checker of conflict-aware solution files (conflicts.md section 5), written apart from the project.

It reads the instance and the solution as plain JSON documents and recomputes,
with its own code (its own map reading, shortest paths, timetable, conflict
test and figures; nothing of ``hybrid_sched`` is imported):

- the rules of conflicts.md section 2 for every stay of every timed path,
- every pair of AGVs against section 3 (plainly: every stay against every
  stay, every edge run against every edge run),
- the task times against the stays,
- every figure of section 4 (and the metrics ``conflicts``, ``execution_delay``),

and returns the list of differences (:func:`check`). :func:`conflicts` lists
the conflicts it finds as plain tuples, so that tests can compare the pair,
the place and the times with what the project reports.

Readings shared with docs/contract-readings.md ("Conflicts"): ``T_a`` of an
AGV with tasks is the completion of its last task, with ``return_to_start``
the arrival of its last stay (where it parks, at its start); an AGV without
tasks has ``T_a = available_at``; the distance of a run over one of several
parallel edges is the length whose travel time fits the run.
"""

from __future__ import annotations

import heapq
import math

RTOL = 1e-9  # the timing tolerance of conflicts.md section 2
FIG_RTOL = 1e-6  # figures compared to the file's

# defaults of problem.md section 2 and conflicts.md section 1, written out here on purpose
AGV_DEFAULTS = {"speed": 1.0, "available_at": 0.0, "max_distance": None}
TASK_DEFAULTS = {"release": 0.0, "due": None, "pickup_service": 0.0, "delivery_service": 0.0, "weight": 1.0}
OBJECTIVE_DEFAULTS = {"makespan": 1.0, "mean_completion": 0.0, "distance": 0.0}
CONSTRAINT_DEFAULTS = {"zeta": 1.5, "balance": "soft", "deadlines": "soft", "return_to_start": False,
                       "conflicts": "off", "clearance": 1.0}
SECONDS = {"s": 1.0, "min": 60.0, "h": 3600.0}


def _eq(x: float, y: float, rtol: float = RTOL) -> bool:
    return abs(x - y) <= rtol * max(1.0, abs(x), abs(y))


def _le(x: float, y: float) -> bool:
    return x <= y + RTOL * max(1.0, abs(x), abs(y))


class Map:
    """Directed lanes of a grid or graph map: ``lanes[u][v]`` = the lengths of the edges u -> v."""

    def __init__(self, doc: dict):
        self.lanes: dict[str, dict[str, list[float]]] = {}
        if "grid" in doc:
            rows = doc["grid"]
            for r, row in enumerate(rows):
                for c, ch in enumerate(row):
                    if ch != ".":
                        continue
                    for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                        rr, cc = r + dr, c + dc
                        if 0 <= rr < len(rows) and 0 <= cc < len(rows[rr]) and rows[rr][cc] == ".":
                            self._add(f"r{r}c{c}", f"r{rr}c{cc}", 1.0)
        else:
            xy = {n["id"]: (n["x"], n["y"]) for n in doc["nodes"]}
            for e in doc["edges"]:
                u, v = e["from"], e["to"]
                length = e.get("length")
                if length is None:
                    length = math.hypot(xy[u][0] - xy[v][0], xy[u][1] - xy[v][1])
                if u == v:
                    continue
                self._add(u, v, float(length))
                if e.get("bidirectional", True):
                    self._add(v, u, float(length))

    def _add(self, u: str, v: str, length: float) -> None:
        self.lanes.setdefault(u, {}).setdefault(v, []).append(length)

    def shortest(self, source: str) -> dict[str, float]:
        """Dijkstra from ``source`` over the lanes (shortest parallel edge)."""
        dist = {source: 0.0}
        heap = [(0.0, source)]
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist[u]:
                continue
            for v, lengths in self.lanes.get(u, {}).items():
                nd = d + min(lengths)
                if nd < dist.get(v, math.inf):
                    dist[v] = nd
                    heapq.heappush(heap, (nd, v))
        return dist


def _stays(route: dict) -> list[tuple[str, float, float]]:
    """``(node, arrive, depart)`` with a null depart as +inf."""
    return [(n, float(a), math.inf if d is None else float(d)) for n, a, d in route.get("timed_path") or []]


def conflicts(instance: dict, solution: dict) -> list[tuple]:
    """Every conflict of conflicts.md section 3, as tuples.

    ``("node", (agv1, agv2), node, ((a1, d1), (a2, d2)))`` or
    ``(kind, (agv1, agv2), (u, v), ((d1, a1), (d2, a2)))`` for ``head-on`` and ``overtaking``, the edge as
    the first AGV runs it; AGVs in instance order, ``None`` for a parked stay's depart.
    """
    c = float(instance.get("constraints", {}).get("clearance", CONSTRAINT_DEFAULTS["clearance"]))
    order = [a["id"] for a in instance["agvs"]]
    routes = sorted(solution["routes"], key=lambda r: order.index(r["agv"]))
    paths = [(r["agv"], _stays(r)) for r in routes]
    out = []

    def shown(t):
        return tuple((x, None if y == math.inf else y) for x, y in t)

    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            (ida, pa), (idb, pb) = paths[i], paths[j]
            for na, a1, d1 in pa:
                for nb, a2, d2 in pb:
                    if na == nb and a1 < d2 + c and a2 < d1 + c:
                        out.append(("node", (ida, idb), na, shown(((a1, d1), (a2, d2)))))
            runs_a = [(s[0], t[0], s[2], t[1]) for s, t in zip(pa, pa[1:])]
            runs_b = [(s[0], t[0], s[2], t[1]) for s, t in zip(pb, pb[1:])]
            for ua, va, da, aa in runs_a:
                for ub, vb, db, ab in runs_b:
                    if (ua, va) == (vb, ub) and da < ab and db < aa:
                        out.append(("head-on", (ida, idb), (ua, va), ((da, aa), (db, ab))))
                    elif (ua, va) == (ub, vb) and ((da < db and aa > ab) or (db < da and ab > aa)):
                        out.append(("overtaking", (ida, idb), (ua, va), ((da, aa), (db, ab))))
    return out


def _earliest(inst: dict, mp: Map, orders: list[list[dict]]) -> tuple[list[float], dict[str, float]]:
    """The earliest timetable of problem.md section 3: ``T_a`` per AGV and each task's completion."""
    back = inst.get("constraints", {}).get("return_to_start", False)
    cache: dict[str, dict[str, float]] = {}

    def d(u: str, v: str) -> float:
        if u not in cache:
            cache[u] = mp.shortest(u)
        return cache[u][v]

    finish, completion = [], {}
    for agv, tasks in zip(inst["agvs"], orders):
        a = {**AGV_DEFAULTS, **agv}
        t, pos = a["available_at"], a["start"]
        for task in tasks:
            k = {**TASK_DEFAULTS, **task}
            start = max(t + d(pos, k["pickup"]) / a["speed"], k["release"])
            t = start + k["pickup_service"] + d(k["pickup"], k["delivery"]) / a["speed"] + k["delivery_service"]
            completion[k["id"]] = t
            pos = k["delivery"]
        if tasks and back:
            t += d(pos, a["start"]) / a["speed"]
        finish.append(t)
    return finish, completion


def _rules(inst: dict, mp: Map, agv: dict, tasks: list[dict], route: dict, back: bool) -> tuple[list[str], float]:
    """Section 2 for one route: the problems found and the length the AGV ran."""
    a = {**AGV_DEFAULTS, **agv}
    name = a["id"]
    stays = _stays(route)
    out: list[str] = []
    if not stays:
        return [f"{name}: no timed_path"], 0.0
    node0, arrive0, depart0 = stays[0]
    if node0 != a["start"] or arrive0 != 0:
        out.append(f"{name}: first stay {stays[0]} is not at start {a['start']} with arrive 0")
    if not _le(a["available_at"], depart0):
        out.append(f"{name}: leaves the start at {depart0} before available_at {a['available_at']}")
    ran = 0.0
    for k in range(len(stays) - 1):
        (u, au, du), (v, av, _) = stays[k], stays[k + 1]
        if du == math.inf:
            out.append(f"{name}: stay {k} parks (depart null) before the last stay")
            continue
        if not _le(au, du):
            out.append(f"{name}: stay {k} departs before it arrives")
        lengths = mp.lanes.get(u, {}).get(v, []) if u != v else []
        fits = [x for x in lengths if _eq(av, du + x / a["speed"])]
        if not fits:
            out.append(f"{name}: stay {k + 1} ({v} at {av}) is not one edge run from {u} departing at {du}")
        else:
            ran += fits[0]
    if stays[-1][2] != math.inf:
        out.append(f"{name}: the last stay does not park (depart is not null)")
    if back and stays[-1][0] != a["start"]:
        out.append(f"{name}: parks at {stays[-1][0]}, not at its start (return_to_start)")
    # the tasks against the stays, in route order
    k, prev = 0, -math.inf
    by_id = {t["id"]: t for t in inst["tasks"]}
    for st in tasks:
        t = {**TASK_DEFAULTS, **by_id[st["task"]]}
        ps, pe, ds, cp = st["pickup_start"], st["pickup_end"], st["delivery_start"], st["completion"]
        if not (_le(t["release"], ps) and _le(prev, ps) and _le(pe, ds)):
            out.append(f"{name}: task {t['id']} starts before its release, the previous task or its pickup end")
        if not (_eq(pe, ps + t["pickup_service"]) and _eq(cp, ds + t["delivery_service"])):
            out.append(f"{name}: task {t['id']} services do not add up")
        for lo, hi, node in ((ps, pe, t["pickup"]), (ds, cp, t["delivery"])):
            while k < len(stays) and not (stays[k][0] == node and _le(stays[k][1], lo) and _le(hi, stays[k][2])):
                k += 1
            if k == len(stays):
                out.append(f"{name}: task {t['id']} [{lo}, {hi}] lies in no later stay at {node}")
                k = 0
                break
        prev = cp
    return out, ran


def figures(instance: dict, solution: dict) -> dict[str, float | None]:
    """Every figure of conflicts.md section 4 for the file's execution (and ``conflicts``, ``execution_delay``)."""
    inst = instance
    mp = Map(inst["map"])
    con = {**CONSTRAINT_DEFAULTS, **inst.get("constraints", {})}
    pen = {"mu": 100.0, "a": 1.0, "b": 1.0, **con.get("penalty", {})}
    obj = {**OBJECTIVE_DEFAULTS, **inst.get("objective", {})}
    tard = {"alpha": 1.0, "k": 1.0, **obj.get("tardiness", {})}
    by_id = {t["id"]: {**TASK_DEFAULTS, **t} for t in inst["tasks"]}
    routes = {r["agv"]: r for r in solution["routes"]}
    orders = [[by_id[st["task"]] for st in routes[a["id"]]["tasks"]] for a in inst["agvs"]]
    early_finish, early_completion = _earliest(inst, mp, orders)
    finish, ran = [], []
    completion: dict[str, float] = {}
    for agv in inst["agvs"]:
        a = {**AGV_DEFAULTS, **agv}
        r = routes[a["id"]]
        _, length = _rules(inst, mp, a, r["tasks"], r, con["return_to_start"])
        ran.append(length)
        for st in r["tasks"]:
            completion[st["task"]] = float(st["completion"])
        if not r["tasks"]:
            finish.append(a["available_at"])
        elif con["return_to_start"]:
            finish.append(max(_stays(r)[-1][1], float(r["tasks"][-1]["completion"])))
        else:
            finish.append(float(r["tasks"][-1]["completion"]))
    m, n = len(finish), len(inst["tasks"])
    t_max, t_avg = max(finish), sum(finish) / m
    e_max, e_sum = max(early_finish), sum(early_finish)
    balance_ratio = e_max * m / e_sum if e_sum > 0 else 1.0
    served = list(completion)
    mean_completion = sum(completion.values()) / len(served) if served else 0.0
    tardy = {j: max(0.0, c - by_id[j]["due"]) for j, c in completion.items() if by_id[j]["due"] is not None}
    mean_tardiness = sum(tardy.values()) / n
    j_pen = 0.0 if con["deadlines"] == "off" else sum(
        tard["alpha"] * by_id[j]["weight"] * x ** tard["k"] for j, x in tardy.items() if x > 0)
    p = 0.0
    gap = e_max - con["zeta"] * (e_sum / m)
    if con["balance"] == "soft" and gap > 0:
        p += gap ** pen["a"]
    for agv, length in zip(inst["agvs"], ran):
        limit = agv.get("max_distance")
        if limit is not None and length > limit:
            p += (length - limit) ** pen["a"]
    if n - len(served):
        p += float(n - len(served)) ** pen["b"]
    distance = sum(ran)
    objective = (obj["makespan"] * t_max + obj["mean_completion"] * mean_completion + obj["distance"] * distance
                 + j_pen + pen["mu"] * p)
    seconds = t_max * SECONDS[inst.get("time_unit", "s")]
    return {
        "makespan": t_max, "mean_agv_completion": t_avg, "balance_ratio": balance_ratio,
        "mean_completion": mean_completion, "mean_tardiness": mean_tardiness, "tardiness_penalty": j_pen,
        "distance": distance, "penalty": p, "objective": objective,
        "throughput_per_hour": len(served) * 3600.0 / seconds if seconds > 0 else None,
        "conflicts": len(conflicts(inst, solution)),
        "execution_delay": sum(c - early_completion[j] for j, c in completion.items()),
    }


def check(instance: dict, solution: dict) -> list[str]:
    """Every difference between the file and conflicts.md (sections 2 to 4); ``[]`` when it holds.

    A conflict or a broken rule is a difference unless the file is ``unknown`` and lists it among its
    ``violations`` (constraint ``conflict`` with the same pair, place and times).
    """
    inst = instance
    con = {**CONSTRAINT_DEFAULTS, **inst.get("constraints", {})}
    mp = Map(inst["map"])
    routes = {r["agv"]: r for r in solution["routes"]}
    problems: list[str] = []
    if [r["agv"] for r in solution["routes"]] != [a["id"] for a in inst["agvs"]]:
        return ["routes do not list every AGV once, in instance order"]
    broken = []
    for agv in inst["agvs"]:
        r = routes[agv["id"]]
        found, _ = _rules(inst, mp, agv, r["tasks"], r, con["return_to_start"])
        broken += found
    found_conflicts = conflicts(inst, solution)
    listed = [v for v in solution["violations"] if v["constraint"] == "conflict"]
    listed_keys = sorted(_key(v["kind"], v["agvs"], v["node"] if v["kind"] == "node" else v["edge"], v["times"])
                         for v in listed)
    found_keys = sorted(_key(*c) for c in found_conflicts)
    if listed_keys != found_keys:
        problems.append(f"violations list conflicts {listed_keys}, the checker finds {found_keys}")
    if solution["status"] in ("feasible", "optimal"):
        problems += [f"status {solution['status']} with a broken rule: {b}" for b in broken]
        problems += [f"status {solution['status']} with a conflict: {c}" for c in found_conflicts]
    want = figures(inst, solution)
    metrics = solution.get("metrics") or {}
    for name, value in want.items():
        got = metrics.get(name)
        if value is None or got is None:
            if value is not got:
                problems.append(f"metrics.{name}: file {got}, checker {value}")
        elif not _eq(float(got), float(value), FIG_RTOL):
            problems.append(f"metrics.{name}: file {got}, checker {value}")
    if solution.get("objective") is not None and not _eq(solution["objective"], want["objective"], FIG_RTOL):
        problems.append(f"objective: file {solution['objective']}, checker {want['objective']}")
    by_id = {t["id"]: {**TASK_DEFAULTS, **t} for t in inst["tasks"]}
    _, early = _earliest(inst, mp, [[by_id[st["task"]] for st in routes[a["id"]]["tasks"]] for a in inst["agvs"]])
    for r in solution["routes"]:
        for st in r["tasks"]:
            if not _le(early[st["task"]], st["completion"]):
                problems.append(f"task {st['task']}: completion {st['completion']} is before the earliest "
                                f"{early[st['task']]}")
    if broken and solution["status"] not in ("feasible", "optimal") and not any(
            v["constraint"] == "timed_path" for v in solution["violations"]):
        problems += [f"broken rule not listed in violations: {b}" for b in broken]
    return problems


def _key(kind, agvs, place, times) -> tuple:
    return (kind, tuple(agvs), place if isinstance(place, str) else tuple(place),
            tuple(tuple("inf" if x is None else round(float(x), 9) for x in t) for t in times))
