"""One-goal MAPF on the MovingAI warehouse map: cuplan 0.1.0 (numpy backend) against this executor.

The first N rows of scenario random-1: agent i from the row's start to its goal. cuplan:
``PrioritizedPlanning(backend="cpu")`` (discrete time, unit grid, no clearance, parks at the goal).
Ours: AGV i at the row's start with one task, pickup = delivery = the goal (services 0), through
``hybrid_sched.execute.execute`` (continuous time, clearance 1, then a move to a parking node out of the
way). Run: ``python cuplan_vs_sipp.py cuplan MAPDIR N`` in a venv with cuplan, ``... ours MAPDIR N`` here.
"""

import sys
import time
from pathlib import Path

which, d, n = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
lines = (d / "warehouse-10-20-10-2-1.map").read_text().split("\n")
rows = [line for line in lines[4:] if line]
scen = [line.split("\t") for line in (d / "scen-random" / "warehouse-10-20-10-2-1-random-1.scen").read_text()
        .split("\n")[1:] if line][:n]
if which == "cuplan":
    import numpy as np
    from cuplan.grid import Grid
    from cuplan.prioritized import PrioritizedPlanning
    from cuplan.problem import Agent, Problem

    obst = np.array([[ch not in ".G" for ch in r] for r in rows])
    agents = [Agent(f"a{i}", (int(s[5]), int(s[4])), (int(s[7]), int(s[6]))) for i, s in enumerate(scen)]
    t, c = time.monotonic(), time.process_time()
    sol = PrioritizedPlanning(backend="cpu").solve(Problem(Grid(obst), agents))
    print(f"cuplan: {n} agents: wall {time.monotonic() - t:.2f} s, cpu {time.process_time() - c:.2f} s, "
          f"solved {sol is not None}, valid {sol.is_valid() if sol else None}")
else:
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.evaluator import evaluate
    from hybrid_sched.execute import execute
    from hybrid_sched.instance import parse_instance
    from hybrid_sched.timed import find_conflicts

    grid = ["".join("." if ch in ".G" else "@" for ch in r) for r in rows]
    doc = {"format": "hybrid-sched/instance@1", "name": "one-goal", "map": {"grid": grid},
           "agvs": [{"id": f"a{i}", "start": f"r{s[5]}c{s[4]}"} for i, s in enumerate(scen)],
           "tasks": [{"id": f"t{i}", "pickup": f"r{s[7]}c{s[6]}", "delivery": f"r{s[7]}c{s[6]}"}
                     for i, s in enumerate(scen)],
           "constraints": {"conflicts": "avoid"}}
    ci = compile_instance(parse_instance(doc))
    routes = [[i] for i in range(n)]
    evaluate(ci, routes)
    t, c = time.monotonic(), time.process_time()
    ex = execute(ci, routes)
    print(f"ours: {n} AGVs: wall {time.monotonic() - t:.2f} s, cpu {time.process_time() - c:.2f} s, "
          f"unresolved {len(ex.unresolved)}, conflicts found {len(find_conflicts(ci, ex.paths))}")
