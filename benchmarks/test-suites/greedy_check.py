"""Does a valid schedule exist? A greedy dispatch checked by the evaluator, for instances with hard deadlines.

``python benchmarks/test-suites/greedy_check.py INSTANCE...``: tasks in release order, each appended to
the route of the AGV that completes it earliest (``hybrid_sched.evaluator.serve``); the routes are then
timed by ``hybrid_sched.evaluator.evaluate``. Prints the objective and the broken hard constraints. A
schedule with none proves the instance feasible; one with a few small ones says it looks feasible.
"""

import sys

from hybrid_sched.evaluator import evaluate, serve
from hybrid_sched.instance import load_instance

for path in sys.argv[1:]:
    ci = load_instance(path)
    free = [float(ci.available_at[a]) for a in range(ci.num_agvs)]
    pos = [int(ci.agv_start[a]) for a in range(ci.num_agvs)]
    routes: list[list[int]] = [[] for _ in range(ci.num_agvs)]
    for j in sorted(range(ci.num_tasks), key=lambda j: ci.release[j]):
        best = min(range(ci.num_agvs), key=lambda a: serve(ci, a, free[a], pos[a], j)[3])
        free[best] = serve(ci, best, free[best], pos[best], j)[3]
        pos[best] = int(ci.fast.delivery[j])
        routes[best].append(j)
    ev = evaluate(ci, routes)
    worst = max((v.amount for v in ev.violations), default=0.0)
    print(f"{path}: objective {ev.objective:.6g}, {len(ev.violations)} broken hard constraints"
          f" (largest {worst:.4g})")
