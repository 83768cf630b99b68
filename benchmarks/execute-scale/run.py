"""Executor scale: fleets of M AGVs x 10 M tasks on the MovingAI warehouse map, the rule's orders executed.

The instance is built here (``build``): the tasks are the rows of the scenario files random-1, random-2, ...
in order (1,000 per file), the AGV starts the start cells of the rows after them, through
``hybrid_sched.movingai.convert`` with its defaults (seed 11), and ``constraints.conflicts: "avoid"``.
The orders are the shortest-distance-first rule's (``solvers.rule.dispatch_shortest_first``). For each
fleet one JSON line: wall and CPU seconds of ``execute``, its stats, the conflicts that
``find_conflicts`` finds in the result, and the executed figures (``evaluate_executed``).

Usage: python benchmarks/execute-scale/run.py MAPF_WAREHOUSE_DIR --agvs 100 200 ... [--tasks 1000 ...]
"""

import argparse
import json
import time
from pathlib import Path

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate, evaluate_executed
from hybrid_sched.execute import execute
from hybrid_sched.instance import parse_instance
from hybrid_sched.movingai import ConvertConfig, convert, read_map, read_scenario
from hybrid_sched.timed import find_conflicts
from solvers.rule import dispatch_shortest_first


def build(d: Path, num_agvs: int, num_tasks: int, seed: int = 11) -> dict:
    """The instance document (see the module docstring)."""
    mp = read_map(d / "warehouse-10-20-10-2-1.map")
    scen = str(d / "scen-random" / "warehouse-10-20-10-2-1-random-{}.scen")
    rows: list = []
    k = 1
    while len(rows) < num_tasks + num_agvs:
        rows += list(read_scenario(scen.format(k), mp))[: num_tasks + num_agvs - len(rows)]
        k += 1
    cfg = ConvertConfig(num_tasks=num_tasks, num_agvs=num_agvs, seed=seed, name=f"mai-wh-t{num_tasks}a{num_agvs}")
    doc = convert(mp, rows, cfg)
    doc["constraints"]["conflicts"] = "avoid"
    return doc


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("dir", type=Path)
    p.add_argument("--agvs", type=int, nargs="+", default=[100])
    p.add_argument("--tasks", type=int, nargs="*", default=None, help="tasks per fleet (default 10 per AGV)")
    p.add_argument("--save", type=Path, default=None, help="write the first instance here")
    args = p.parse_args()
    for i, m in enumerate(args.agvs):
        n = args.tasks[i] if args.tasks else 10 * m
        doc = build(args.dir, m, n)
        if args.save is not None and i == 0:
            args.save.write_text(json.dumps(doc))
        ci = compile_instance(parse_instance(doc))
        routes = dispatch_shortest_first(ci)
        ideal = evaluate(ci, routes)  # the distance rows are made here, outside the executor's clock
        wall, cpu = time.monotonic(), time.process_time()
        ex = execute(ci, routes)
        wall, cpu = time.monotonic() - wall, time.process_time() - cpu
        ev = evaluate_executed(ci, routes, ex)
        print(json.dumps({
            "agvs": m, "tasks": n, "execute_wall_s": round(wall, 3), "execute_cpu_s": round(cpu, 3),
            "stats": {k: (round(v, 3) if isinstance(v, float) else v) for k, v in ex.stats.items()},
            "conflicts_found": len(find_conflicts(ci, ex.paths)), "violations": len(ev.violations),
            "ideal_objective": ideal.objective, "executed_objective": ev.objective,
            "execution_delay": ev.metrics["execution_delay"],
            "stays": sum(len(path) for path in ex.paths),
        }), flush=True)


if __name__ == "__main__":
    main()
