"""The browser view of a solution: one self-contained HTML page (``hybrid-sched view``).

``hybrid-sched view SOLUTION --instance INSTANCE --output view.html`` writes a
single HTML file with its CSS, its JavaScript and the data inline: no external
URL, no CDN, no web font, so the page works offline from a ``file://`` URL.
It shows

- the map (grid cells, or graph nodes and edges, drawn on a canvas once),
- the AGVs moving over time: positions interpolated along each AGV's timed
  path (conflicts.md section 2), with play, pause, a time slider (scrub) and
  a speed choice,
- a Gantt chart per AGV (travel empty, waiting, pickup, travel loaded,
  delivery, moves after the last task; late tasks outlined in red with their
  due time marked) with the current time as a cursor,
- the conflicts (constraint ``conflict``: node, head-on, overtaking) ringed in
  red on the map while they happen and marked on both AGVs' Gantt rows, and a
  list of them and of the late tasks (a click jumps to the moment).

A solution without ``timed_path`` (``conflicts: off``) is drawn on the earliest
timetable: each AGV runs the per-task ``path`` of the file at its speed, or
straight lines between the key nodes when the file has no paths; the page says
so, and conflicts are not checked there.

The file is checked first (:func:`hybrid_sched.solution.check_solution`: the
times, figures and violations are the evaluator's); an inconsistent file is
refused. The page reads only what is checked: task times and tardiness from the
evaluation, conflicts from the evaluation too (:func:`hybrid_sched.timed.find_conflicts`
on the file's timed paths). Times in the page are rounded to 1e-6 (a picture, not a
figure); paths are stored as node indices and time steps, so that 200 AGVs on a
10,000-cell map stay a few MB.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hybrid_sched.errors import InputError

if TYPE_CHECKING:  # imported lazily: `hybrid-sched --help` must not pay for numpy
    from hybrid_sched.compiled import CompiledInstance

SEGMENT_KINDS = ("empty", "wait", "pickup", "loaded", "delivery", "after")
"""Gantt segment kinds, in the order of their codes in the page's data."""
_KIND = {k: i for i, k in enumerate(SEGMENT_KINDS)}
_KIND["return"] = _KIND["after"]  # plot.schedule_segments' return leg

TIME_DIGITS = 6
"""Decimals kept of every time written into the page."""


def _t(x: float) -> float | int:
    """A time for the page: rounded to :data:`TIME_DIGITS`, an int when whole (shorter JSON)."""
    r = round(float(x), TIME_DIGITS)
    return int(r) if r.is_integer() and abs(r) < 2**53 else r


class _Nodes:
    """Node ids -> the page's node numbers (grid: ``row * width + col``; graph, euclidean: map order)."""

    def __init__(self, ci: CompiledInstance):
        mp = ci.instance.map
        self.grid = mp.kind == "grid"
        if self.grid:
            self.width = len(mp.grid[0]) if mp.grid else 0
            self._index = None
        else:
            self._index = {n.id: i for i, n in enumerate(mp.nodes)}

    def __call__(self, node: str) -> int:
        if self._index is not None:
            return self._index[node]
        r, c = node[1:].split("c")
        return int(r) * self.width + int(c)


def _map_data(ci: CompiledInstance) -> dict[str, Any]:
    """The map for the page: grid rows, or node coordinates and edges (as node-number pairs)."""
    mp = ci.instance.map
    if mp.kind == "grid":
        rows = list(mp.grid or ())
        return {"kind": "grid", "width": len(rows[0]) if rows else 0, "height": len(rows), "rows": rows}
    index = {n.id: i for i, n in enumerate(mp.nodes)}
    out: dict[str, Any] = {"kind": mp.kind, "x": [n.x for n in mp.nodes], "y": [n.y for n in mp.nodes]}
    if mp.kind == "graph":
        out["edges"] = [[index[e.source], index[e.target], 1 if e.bidirectional else 0] for e in mp.edges]
    return out


def _waypoints_timed(timed_path: Sequence[Sequence[Any]], node: _Nodes) -> list[float | int]:
    """A timed path as ``[node, dt, node, dt, ...]``: one waypoint per arrival and one per later departure.

    ``dt`` is the step from the previous waypoint's (rounded) time; the AGV is
    at a waypoint's node at its time and moves in a straight line at constant
    speed to the next one (conflicts.md section 2: edges are run at constant
    speed, never stopping on them). After the last waypoint it parks.
    """
    out: list[float | int] = []
    prev = 0.0
    for n, arrive, depart in timed_path:
        k = node(n)
        for t in (arrive,) if depart is None or depart == arrive else (arrive, depart):
            r = _t(t)
            out += [k, _t(r - prev)]
            prev = r
    return out


def _waypoints_ideal(ci: CompiledInstance, doc: Mapping[str, Any], a: int, node: _Nodes,
                     use_paths: bool) -> list[float | int]:
    """AGV ``a`` on the earliest timetable, as :func:`_waypoints_timed` writes it.

    It leaves its position when its previous task completes (or at
    ``available_at``), runs the file's ``path`` (or a straight line) at its
    speed, waits at the pickup until ``pickup_start``, and so on.
    """
    inst = ci.instance
    agv = inst.agvs[a]
    task_index = {t.id: j for j, t in enumerate(inst.tasks)}
    points: list[tuple[str, float]] = [(agv.start, 0.0)]
    pos, t_free = agv.start, float(agv.available_at)

    def run(path: Sequence[str], t0: float, t1: float) -> None:
        # times along the path in proportion to the edge lengths (t1 - t0 = length / speed)
        if len(path) < 2:
            return
        if inst.map.kind == "euclidean" or not use_paths:
            lengths = [1.0] * (len(path) - 1)
        else:
            g = ci.map_graph
            lengths = [g.edge_length(u, v) or 1.0 for u, v in zip(path, path[1:])]
        total = sum(lengths) or 1.0
        acc = 0.0
        points.append((path[0], t0))
        for n, length in zip(path[1:], lengths):
            acc += length
            points.append((n, t0 + (t1 - t0) * acc / total))

    for entry in doc["routes"][a]["tasks"]:
        t = inst.tasks[task_index[entry["task"]]]
        j = task_index[entry["task"]]
        path = entry.get("path") if use_paths else None
        if path:
            k = list(path).index(t.pickup)
            empty, loaded = list(path[:k + 1]), list(path[k:])
        else:
            empty, loaded = [pos, t.pickup], [t.pickup, t.delivery]
        arrive = t_free + float(ci.dist[ci.key_index[pos], ci.pickup[j]]) / agv.speed
        arrive = min(arrive, entry["pickup_start"])
        if pos != t.pickup:
            run(empty, t_free, arrive)
        points.append((t.pickup, entry["pickup_end"]))
        if t.pickup != t.delivery:
            run(loaded, entry["pickup_end"], entry["delivery_start"])
        points.append((t.delivery, entry["completion"]))
        pos, t_free = t.delivery, float(entry["completion"])
    if inst.constraints.return_to_start and doc["routes"][a]["tasks"] and pos != agv.start:
        back = ci.path(pos, agv.start) if use_paths else [pos, agv.start]
        run(back, t_free, t_free + float(ci.dist[ci.key_index[pos], ci.agv_start[a]]) / agv.speed)
    out: list[float | int] = []
    prev = 0.0
    last: tuple[str, float] | None = None
    for n, t in points:
        if last is not None and last[0] == n and abs(last[1] - t) < 1e-12:
            continue
        r = _t(t)
        out += [node(n), _t(r - prev)]
        prev, last = r, (n, t)
    return out


def _segments_timed(route: Mapping[str, Any], task_index: Mapping[str, int]) -> list[list[float | int]]:
    """Gantt segments of a route from its timed path and task times: ``[start, end, kind, task]``.

    Moves are ``empty`` or ``loaded`` (between a task's ``pickup_end`` and
    ``delivery_start``) and ``after`` past the last completion; stays outside
    the service times are ``wait`` (for a release or for another AGV).
    """
    tasks = route["tasks"]
    services = sorted([(e["pickup_start"], e["pickup_end"], "pickup", task_index[e["task"]]) for e in tasks]
                      + [(e["delivery_start"], e["completion"], "delivery", task_index[e["task"]]) for e in tasks])
    loaded = [(e["pickup_end"], e["delivery_start"], task_index[e["task"]]) for e in tasks]
    last_completion = max((e["completion"] for e in tasks), default=-math.inf)
    segs: list[list[float | int]] = []

    def add(s: float, e: float, kind: str, task: int) -> None:
        if e - s <= 0:
            return
        if segs and segs[-1][2] == _KIND[kind] and segs[-1][3] == task and abs(segs[-1][1] - _t(s)) < 1e-9:
            segs[-1][1] = _t(e)  # a run of moves of one kind is one bar
        else:
            segs.append([_t(s), _t(e), _KIND[kind], task])

    def task_of_move(s: float, e: float) -> tuple[str, int]:
        mid = (s + e) / 2
        for pe, ds, j in loaded:
            if pe <= mid <= ds:
                return "loaded", j
        if mid >= last_completion:
            return "after", -1
        nxt = next((j for ps, _pe, kind, j in services if kind == "pickup" and ps >= mid), -1)
        return "empty", nxt

    stays = route.get("timed_path") or []
    for (_n, arrive, depart), nxt in zip(stays, list(stays[1:]) + [None]):
        if depart is not None:
            # the stay, minus the service intervals inside it
            cursor = arrive
            for s, e, _kind, _j in services:
                if e <= cursor or s >= depart:
                    continue
                add(cursor, min(s, depart), "wait", -1)
                cursor = max(cursor, e)
            add(cursor, depart, "wait", -1)
        if nxt is not None and depart is not None:
            kind, j = task_of_move(depart, nxt[1])
            add(depart, nxt[1], kind, j)
    for s, e, kind, j in services:
        segs.append([_t(s), _t(e), _KIND[kind], j])
    segs.sort(key=lambda x: (x[0], x[1]))
    return segs


def _conflicts(ci: CompiledInstance, conflicts: Sequence[Any], node: _Nodes) -> list[dict[str, Any]]:
    """The conflicts of the file's timed paths (:class:`hybrid_sched.timed.Conflict`), for the page.

    ``window`` is the stretch of time in which the two AGVs clash (node: both
    stays, widened by the clearance, overlap; head-on and overtaking: both run
    the edge), shown on the map while the clock is inside it.
    """
    agv_index = {a.id: i for i, a in enumerate(ci.instance.agvs)}
    c = float(ci.instance.constraints.clearance)
    out = []
    for conflict in conflicts:
        (s1, e1), (s2, e2) = conflict.times
        inf = math.inf
        e1 = inf if e1 is None else e1
        e2 = inf if e2 is None else e2
        if conflict.kind == "node":
            lo, hi = max(s1, s2), min(e1 + c, e2 + c)
        else:
            lo, hi = max(s1, s2), min(e1, e2)
        lo, hi = min(lo, hi), max(lo, hi)
        item: dict[str, Any] = {
            "kind": conflict.kind,
            "agvs": [agv_index[x] for x in conflict.agvs],
            "times": [[_t(s1), None if e1 == inf else _t(e1)], [_t(s2), None if e2 == inf else _t(e2)]],
            "window": [_t(lo), None if hi == inf else _t(hi)],
        }
        if conflict.node is not None:
            item["node"] = node(conflict.node)
            item["label"] = conflict.node
        if conflict.edge is not None:
            item["edge"] = [node(conflict.edge[0]), node(conflict.edge[1])]
            item["label"] = f"{conflict.edge[0]} -> {conflict.edge[1]}"
        out.append(item)
    return out


def view_data(ci: CompiledInstance, doc: Mapping[str, Any], *, source: str | None = None) -> dict[str, Any]:
    """The data the page draws, after the file has been checked.

    Parameters
    ----------
    ci
        The compiled instance the solution is for.
    doc
        The solution document (``hybrid-sched/solution@1``).
    source
        The solution file's name, for error messages.

    Returns
    -------
    dict
        JSON-serialisable: ``meta`` (names, status, figures, notes), ``map``,
        ``agvs`` (id, waypoints ``[node, dt, ...]``, Gantt ``segments``),
        ``tasks`` (id, nodes, AGV, times, due, tardiness), ``conflicts``.

    Raises
    ------
    InputError
        When the document is malformed, or its times, figures or violations
        disagree with the evaluator (the first disagreement is named).
    """
    from hybrid_sched.plot import schedule_segments
    from hybrid_sched.solution import consistent_check

    check = consistent_check(ci, doc, source, "view")
    ev = check.evaluation
    inst = ci.instance
    node = _Nodes(ci)
    task_index = {t.id: j for j, t in enumerate(inst.tasks)}
    timed = bool(doc["routes"]) and all(r.get("timed_path") for r in doc["routes"])
    has_paths = any(e.get("path") for r in doc["routes"] for e in r["tasks"])
    notes = []
    if timed:
        notes.append("AGVs move along the solution's timed paths (conflicts.md section 2).")
    else:
        notes.append("This solution has no timed paths: the AGVs are drawn on the earliest timetable "
                     + ("along the per-task paths of the file" if has_paths else
                        "along straight lines between the key nodes (the file has no paths)")
                     + "; AGVs never interact there, and conflicts are not checked.")
    ideal_segments = None if timed else schedule_segments(ci, doc)
    agvs = []
    horizon = 0.0
    for a, route in enumerate(doc["routes"]):
        if timed:
            waypoints = _waypoints_timed(route["timed_path"], node)
            segments = _segments_timed(route, task_index)
        else:
            waypoints = _waypoints_ideal(ci, doc, a, node, has_paths)
            segments = [[_t(s), _t(e), _KIND[kind], task_index[tid] if tid else -1]
                        for s, e, kind, tid in ideal_segments[a]]
        horizon = max(horizon, sum(waypoints[1::2]), max((s[1] for s in segments), default=0.0))
        agvs.append({"id": inst.agvs[a].id, "start": node(inst.agvs[a].start), "waypoints": waypoints,
                     "segments": segments})
    agv_of = {e["task"]: a for a, r in enumerate(doc["routes"]) for e in r["tasks"]}
    entry_of = {e["task"]: e for r in doc["routes"] for e in r["tasks"]}
    tasks = []
    for j, t in enumerate(inst.tasks):
        e = entry_of.get(t.id)
        tasks.append({
            "id": t.id, "pickup": node(t.pickup), "delivery": node(t.delivery), "release": _t(t.release),
            "due": None if t.due is None else _t(t.due), "agv": agv_of.get(t.id, -1),
            "times": None if e is None else [_t(e[k]) for k in ("pickup_start", "pickup_end", "delivery_start",
                                                              "completion")],
            "tardiness": _t(ev.tardiness[j]) if e is not None else 0,
        })
    # the checked evaluation's conflicts: timed.find_conflicts on the file's timed paths
    conflicts = _conflicts(ci, ev.conflicts, node) if timed else []
    metrics = doc.get("metrics") or {}
    return {
        "meta": {
            "instance": inst.name, "solver": doc.get("solver"), "status": doc.get("status"),
            "objective": doc.get("objective"), "bound": doc.get("bound"), "time_unit": inst.time_unit,
            "metrics": {k: v for k, v in metrics.items() if v is not None},
            "timed": timed, "conflicts_mode": inst.constraints.conflicts,
            "clearance": inst.constraints.clearance, "horizon": _t(horizon),
            "notes": notes, "segment_kinds": list(SEGMENT_KINDS),
            "violations": [v.to_dict() for v in check.violations if v.constraint != "conflict"][:50],
        },
        "map": _map_data(ci),
        "agvs": agvs,
        "tasks": tasks,
        "conflicts": conflicts,
    }


def _asset(name: str) -> str:
    return resources.files("hybrid_sched").joinpath("view_assets", name).read_text(encoding="utf-8")


def _script_json(data: Any) -> str:
    """JSON safe inside ``<script>``: no ``</script>``, no ``<!--``, no line separators that end a JS string."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return (text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
            .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029"))


def render_html(data: Mapping[str, Any], *, title: str | None = None) -> str:
    """The self-contained page: the template with the CSS, the JavaScript and the data inline."""
    meta = data["meta"]
    head = title or f"{meta['instance']} - {meta['solver']} ({meta['status']})"
    page = _asset("view.html").replace("__TITLE__", html.escape(head))  # the template's two places
    for key, value in (("/*__CSS__*/", _asset("view.css")), ("/*__JS__*/", _asset("view.js")),
                       ("/*__DATA__*/", _script_json(data))):  # the data last: nothing is replaced inside it
        page = page.replace(key, value, 1)
    return page


def write_view(ci: CompiledInstance, doc: Mapping[str, Any], output: str | Path, *, source: str | None = None,
               title: str | None = None) -> Path:
    """Check a solution document and write its page to ``output``; returns the path."""
    import os

    text = render_html(view_data(ci, doc, source=source), title=title)
    output = Path(output)
    tmp = output.with_name(f".{output.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, output)
    finally:
        tmp.unlink(missing_ok=True)
    return output


# -- command line ------------------------------------------------------------------

def add_view_arguments(p) -> None:
    """The arguments of ``hybrid-sched view``."""
    p.add_argument("solution", help="solution file (hybrid-sched/solution@1)")
    p.add_argument("--instance", "-i", required=True, help="the instance file the solution is for")
    p.add_argument("--output", "-o", help="HTML file to write (default: SOLUTION with .html)")
    p.add_argument("--title", help="title of the page (default: instance, solver, status)")


def cmd_view(args) -> int:
    """Run ``hybrid-sched view``: exit 0 with the page written, 2 on a bad or inconsistent file."""
    import sys

    from hybrid_sched.instance import load_instance
    from hybrid_sched.jsonio import check_writable, read_json_file

    output = args.output or str(Path(args.solution).with_suffix(".html"))
    check_writable(output)
    ci = load_instance(args.instance)
    doc = read_json_file(args.solution)
    try:
        path = write_view(ci, doc, output, source=args.solution, title=args.title)
    except OSError as exc:
        raise InputError(f"--output: cannot write: {exc.strerror}", output) from None
    size_kb = path.stat().st_size / 1024
    print(f"{args.solution}: view written to {path} ({size_kb:.0f} KB, self-contained; open it in a browser)",
          file=sys.stderr)
    return 0
