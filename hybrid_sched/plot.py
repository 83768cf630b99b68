"""Pictures: the schedule of a solution file (Gantt chart and routes on the map), and benchmark plots.

``hybrid-sched plot SOLUTION --instance INSTANCE`` draws, for every AGV, a
row of the Gantt chart (empty travel, waiting for a release, pickup service,
loaded travel, delivery service, the return leg; late tasks outlined in red
with their due time marked) above the map with the routes (a grid is drawn
as an image of its blocked cells; graph edges as grey lines; each AGV's legs
as polylines through the solution's ``path`` nodes, or straight lines when
the file has no paths; empty legs dashed, loaded legs solid).

The times are read from the solution file, after
:func:`hybrid_sched.solution.check_solution` has confirmed that they are the
evaluator's earliest timetable; only the split of the time between a task's
previous completion and its pickup start into empty travel and waiting is
derived, from the travel distance ``ci.dist / speed`` (timing data, not a
figure). Every plot uses matplotlib's Agg backend and writes a PNG.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hybrid_sched.errors import InputError

if TYPE_CHECKING:  # imported lazily: `hybrid-sched --help` must not pay for numpy
    from hybrid_sched.compiled import CompiledInstance

log = logging.getLogger(__name__)

SEGMENT_COLORS = {
    "empty": "#9ecae1",
    "wait": "#eeeeee",
    "pickup": "#fdae6b",
    "loaded": "#3182bd",
    "delivery": "#e6550d",
    "return": "#c6dbef",
}
SEGMENT_LABELS = {
    "empty": "empty travel", "wait": "waiting (release)", "pickup": "pickup service",
    "loaded": "loaded travel", "delivery": "delivery service", "return": "return to start",
}
MAX_LABELLED_TASKS = 60
"""Above this many tasks the task ids are left off the chart and the map."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def schedule_segments(ci: CompiledInstance, doc: Mapping[str, Any]) -> list[list[tuple[float, float, str, str]]]:
    """The Gantt segments of a (checked) solution document, per AGV in instance order.

    Returns
    -------
    list
        ``segments[a]`` is a list of ``(start, end, kind, task_id)`` with kind
        in ``empty, wait, pickup, loaded, delivery, return``; zero-length
        segments are left out.
    """
    inst = ci.instance
    task_index = {t.id: j for j, t in enumerate(inst.tasks)}
    out: list[list[tuple[float, float, str, str]]] = []
    for a, route in enumerate(doc["routes"]):
        agv = inst.agvs[a]
        segs: list[tuple[float, float, str, str]] = []
        t_free = agv.available_at
        pos = int(ci.agv_start[a])
        for entry in route["tasks"]:
            j = task_index[entry["task"]]
            tid = entry["task"]
            arrive = t_free + float(ci.dist[pos, ci.pickup[j]]) / agv.speed
            # waiting = pickup_start - arrival; float noise in the file must not draw a negative bar
            arrive = min(arrive, entry["pickup_start"])
            segs += [(t_free, arrive, "empty", tid), (arrive, entry["pickup_start"], "wait", tid),
                     (entry["pickup_start"], entry["pickup_end"], "pickup", tid),
                     (entry["pickup_end"], entry["delivery_start"], "loaded", tid),
                     (entry["delivery_start"], entry["completion"], "delivery", tid)]
            t_free = entry["completion"]
            pos = int(ci.delivery[j])
        if inst.constraints.return_to_start and route["tasks"]:
            back = float(ci.dist[pos, ci.agv_start[a]]) / agv.speed
            segs.append((t_free, t_free + back, "return", ""))
        out.append([s for s in segs if s[1] - s[0] > 0])
    return out


def _node_xy(ci: CompiledInstance) -> dict[str, tuple[float, float]]:
    return {n.id: (n.x, n.y) for n in ci.instance.map.nodes}


def _draw_map(ax, ci: CompiledInstance) -> None:
    import numpy as np

    mp = ci.instance.map
    if mp.kind == "grid":
        rows = mp.grid or ()
        blocked = np.array([[c == "@" for c in row] for row in rows], dtype=float)
        h, w = blocked.shape
        ax.imshow(blocked, cmap="Greys", vmin=0, vmax=1.6, origin="upper", interpolation="nearest",
                  extent=(-0.5, w - 0.5, h - 0.5, -0.5), zorder=0)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
    else:
        xy = _node_xy(ci)
        from hybrid_sched.compiled import _edge_list

        if mp.kind == "graph":
            for u, v, _length in _edge_list(ci.instance):
                (x0, y0), (x1, y1) = xy[u], xy[v]
                ax.plot([x0, x1], [y0, y1], color="#bbbbbb", lw=0.8, zorder=1)
        xs, ys = zip(*xy.values())
        ax.scatter(xs, ys, s=6, color="#999999", zorder=2)
    ax.set_aspect("equal", adjustable="datalim" if mp.kind != "grid" else "box")


def _split_path(path: Sequence[str], pickup: str) -> tuple[list[str], list[str]]:
    """Empty and loaded part of a leg path (they share the pickup node)."""
    k = list(path).index(pickup)
    return list(path[:k + 1]), list(path[k:])


def plot_solution(ci: CompiledInstance, doc: Mapping[str, Any], output: str | Path, *,
                  source: str | None = None, title: str | None = None) -> Path:
    """Draw the Gantt chart and the routes of a solution document into a PNG.

    Parameters
    ----------
    ci
        The compiled instance the solution is for.
    doc
        The solution document (``hybrid-sched/solution@1``).
    output
        Where to write the PNG.
    source
        The solution file's name, for error messages.

    Raises
    ------
    InputError
        When the document is malformed, or its times, figures or violations
        disagree with the evaluator (the first disagreement is named).
    """
    from hybrid_sched.solution import consistent_check

    ev = consistent_check(ci, doc, source, "plot").evaluation
    inst = ci.instance
    task_index = {t.id: j for j, t in enumerate(inst.tasks)}
    segments = schedule_segments(ci, doc)
    label_tasks = inst.num_tasks <= MAX_LABELLED_TASKS
    plt = _pyplot()
    from matplotlib.patches import Patch

    m = inst.num_agvs
    fig, (ax_g, ax_m) = plt.subplots(2, 1, figsize=(11, 4 + 0.45 * m + 5),
                                     gridspec_kw={"height_ratios": [1 + 0.35 * m, 5]})
    # -- Gantt chart: one row per AGV, top to bottom in instance order ---------------
    for a, segs in enumerate(segments):
        y = m - 1 - a
        for start, end, kind, _tid in segs:
            ax_g.barh(y, end - start, left=start, height=0.6, color=SEGMENT_COLORS[kind],
                      edgecolor="#999999" if kind == "wait" else "none", hatch="///" if kind == "wait" else None,
                      lw=0)
        for entry in doc["routes"][a]["tasks"]:
            j = task_index[entry["task"]]
            late = ev.tardiness[j] > 0
            ax_g.barh(y, entry["completion"] - entry["pickup_start"], left=entry["pickup_start"], height=0.6,
                      fill=False, edgecolor="red" if late else "#555555", lw=1.6 if late else 0.5)
            if late:
                ax_g.plot([inst.tasks[j].due] * 2, [y - 0.38, y + 0.38], color="red", lw=1.2)
            if label_tasks:
                ax_g.text((entry["pickup_start"] + entry["completion"]) / 2, y, entry["task"], ha="center",
                          va="center", fontsize=7, color="red" if late else "black")
    ax_g.set_yticks(range(m), [inst.agvs[m - 1 - i].id for i in range(m)])
    ax_g.set_xlim(left=0.0)
    ax_g.set_xlabel(f"time [{inst.time_unit}]")
    handles = [Patch(facecolor=SEGMENT_COLORS[k], edgecolor="#999999" if k == "wait" else SEGMENT_COLORS[k],
                     hatch="///" if k == "wait" else None, label=SEGMENT_LABELS[k]) for k in SEGMENT_COLORS
               if k != "return" or inst.constraints.return_to_start]
    handles.append(Patch(fill=False, edgecolor="red", lw=1.6, label="late task (red tick: due time)"))
    ax_g.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    metrics = doc.get("metrics") or {}
    head = title or (f"{doc['instance']} - {doc['solver']} ({doc['status']})" +
                     (f", objective {metrics['objective']:.6g}, makespan {metrics['makespan']:.6g}"
                      if metrics.get("objective") is not None else ""))
    ax_g.set_title(head)
    ax_g.grid(axis="x", color="#dddddd", lw=0.5)
    ax_g.set_axisbelow(True)
    # -- routes on the map -----------------------------------------------------------
    _draw_map(ax_m, ci)
    xy = _node_xy(ci)
    colors = plt.get_cmap("tab10" if m <= 10 else "tab20")
    for a, route in enumerate(doc["routes"]):
        color = colors(a % colors.N)
        off = (a - (m - 1) / 2) * (0.08 if inst.map.kind == "grid" else 0.0)
        pos = inst.agvs[a].start
        for entry in route["tasks"]:
            t = inst.tasks[task_index[entry["task"]]]
            path = entry.get("path") or [pos, t.pickup, t.delivery]
            empty, loaded = _split_path(path, t.pickup)
            for part, style in ((empty, "--"), (loaded, "-")):
                if len(part) > 1:
                    ax_m.plot([xy[n][0] + off for n in part], [xy[n][1] + off for n in part], ls=style,
                              color=color, lw=1.6 if style == "-" else 1.0, zorder=3)
            pos = t.delivery
        if inst.constraints.return_to_start and route["tasks"]:
            back = ci.path(pos, inst.agvs[a].start)
            ax_m.plot([xy[n][0] + off for n in back], [xy[n][1] + off for n in back], ls=":", color=color,
                      lw=1.0, zorder=3)
        sx, sy = xy[inst.agvs[a].start]
        ax_m.scatter([sx], [sy], marker="s", s=70, color=color, edgecolor="black", zorder=5,
                     label=inst.agvs[a].id)
    for j, t in enumerate(inst.tasks):
        (px, py), (dx, dy) = xy[t.pickup], xy[t.delivery]
        late = ev.tardiness[j] > 0
        ax_m.scatter([px], [py], marker="^", s=40, color="white", edgecolor="red" if late else "black", zorder=4)
        ax_m.scatter([dx], [dy], marker="v", s=40, color="black", edgecolor="red" if late else "black", zorder=4)
        if label_tasks:
            ax_m.annotate(t.id, (px, py), textcoords="offset points", xytext=(4, 4), fontsize=7,
                          color="red" if late else "black")
    ax_m.set_title("routes: dashed empty, solid loaded, dotted return; ^ pickup, v delivery, squares AGV starts"
                   + ("" if any(e.get("path") for r in doc["routes"] for e in r["tasks"]) else " (straight lines)"),
                   fontsize=9)
    ax_m.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    output = Path(output)
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return output


# -- benchmark plots ----------------------------------------------------------------

_LINESTYLES = ("-", "--", "-.", ":")  # overlapping solvers stay visible

def plot_gap_vs_time(rows: Sequence[Mapping[str, Any]], output: str | Path, *, title: str = "") -> Path:
    """Mean gap to the best known value against the time budget, one line per solver.

    ``rows`` are summary rows of one suite (``solver``, ``time_limit_s``,
    ``mean_gap_best_pct``); rows without a gap are left out.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    limits = sorted({float(r["time_limit_s"]) for r in rows})
    for k, solver in enumerate(sorted({r["solver"] for r in rows})):
        pts = sorted((float(r["time_limit_s"]), r["mean_gap_best_pct"]) for r in rows
                     if r["solver"] == solver and r["mean_gap_best_pct"] is not None)
        if pts:
            ax.plot(*zip(*pts), marker="os^vDx"[k % 6], ls=_LINESTYLES[k % 4], label=solver)
    if len(limits) > 1 and limits[-1] / limits[0] >= 5:
        ax.set_xscale("log")
    ax.set_xticks(limits, [f"{t:g}" for t in limits])
    ax.set_xlabel("time limit per instance [s]")
    ax.set_ylabel("mean gap to best known [%]")
    ax.set_title(title, fontsize=10)
    ax.grid(color="#dddddd", lw=0.5)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no solver has a gap (no valid schedule or no best known value)",
                transform=ax.transAxes, ha="center")
    fig.tight_layout()
    output = Path(output)
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return output


def performance_ratios(means: Mapping[str, Mapping[str, float]], instances: Sequence[str]) -> dict[str, list[float]]:
    """Dolan-More performance ratios: per solver, ``objective / best objective of any solver`` per instance.

    ``inf`` where the solver has no valid schedule for the instance.
    Instances no solver has a schedule for are left out. When the best
    objective is not positive the ratio is ``1 + (objective - best)`` (the
    ratio is undefined there; objectives of this project are >= 0, so this
    only covers a best of exactly 0).
    """
    out: dict[str, list[float]] = {s: [] for s in means}
    for inst in instances:
        vals = {s: m[inst] for s, m in means.items() if inst in m}
        if not vals:
            continue
        best = min(vals.values())
        for s in means:
            v = vals.get(s)
            if v is None:
                out[s].append(math.inf)
            else:
                out[s].append(v / best if best > 0 else 1.0 + (v - best))
    return out


def plot_performance_profile(means: Mapping[str, Mapping[str, float]], instances: Sequence[str],
                             output: str | Path, *, title: str = "") -> Path:
    """Dolan-More performance profile: fraction of instances within a factor tau of the best solver."""
    import numpy as np

    ratios = performance_ratios(means, instances)
    finite = [r for rs in ratios.values() for r in rs if math.isfinite(r)]
    top = max(finite + [1.0])
    taus = np.geomspace(1.0, max(top * 1.05, 1.01), 400)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, solver in enumerate(sorted(ratios)):
        r = np.asarray(ratios[solver], dtype=float)
        if r.size == 0:
            continue
        rho = [(r <= tau).mean() for tau in taus]
        ax.step(taus, rho, where="post", ls=_LINESTYLES[k % 4], label=solver)
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("tau (objective / best objective of the solvers)")
    ax.set_ylabel("fraction of instances within tau")
    ax.set_title(title, fontsize=10)
    ax.grid(color="#dddddd", lw=0.5)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    output = Path(output)
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return output


# -- command line ------------------------------------------------------------------

def add_plot_arguments(p) -> None:
    """The arguments of ``hybrid-sched plot``."""
    p.add_argument("solution", help="solution file (hybrid-sched/solution@1)")
    p.add_argument("--instance", "-i", required=True, help="the instance file the solution is for")
    p.add_argument("--output", "-o", help="PNG to write (default: SOLUTION with .png)")
    p.add_argument("--title", help="title of the chart (default: instance, solver, status, objective)")


def cmd_plot(args) -> int:
    """Run ``hybrid-sched plot``: exit 0 with the PNG written, 2 on a bad or inconsistent file."""
    import sys

    from hybrid_sched.instance import load_instance
    from hybrid_sched.jsonio import read_json_file

    ci = load_instance(args.instance)
    doc = read_json_file(args.solution)
    output = args.output or str(Path(args.solution).with_suffix(".png"))
    try:
        path = plot_solution(ci, doc, output, source=args.solution, title=args.title)
    except OSError as exc:
        raise InputError(f"--output: cannot write: {exc.strerror}", output) from None
    print(f"{args.solution}: plot written to {path}", file=sys.stderr)
    return 0
