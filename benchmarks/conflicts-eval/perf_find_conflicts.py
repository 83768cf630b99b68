"""find_conflicts and path_problems on 200,000 stays (100 AGVs x 2,000 random steps, 100 x 100 grid).

The baseline, the first pure-Python sweep (commit d997372), runs in the same invocation on the same paths.
Run from this folder: ``nice -n 10 python perf_find_conflicts.py``.
"""

import random
import subprocess
import sys
import time
import types

from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import parse_instance
from hybrid_sched.timed import Execution, Stay, find_conflicts, path_problems

W = H = 100
doc = {"format": "hybrid-sched/instance@1", "name": "p", "map": {"grid": ["." * W] * H},
       "agvs": [{"id": f"a{i}", "start": f"r{i}c0"} for i in range(100)],
       "tasks": [{"id": "t", "pickup": "r0c1", "delivery": "r0c2"}], "constraints": {"conflicts": "avoid"}}
ci = compile_instance(parse_instance(doc))
rng = random.Random(0)
paths = []
for i in range(100):
    r, c, t = i, 0, 0.0
    p = []
    for _ in range(2000):
        d = t + rng.choice([0, 0, 0, 1])
        p.append(Stay(f"r{r}c{c}", t, d))
        dr, dc = rng.choice([(0, 1), (1, 0), (0, -1), (-1, 0)])
        if 0 <= r + dr < H and 0 <= c + dc < W:
            r, c = r + dr, c + dc
        else:
            r, c = r - dr, c - dc
        t = d + 1
    p.append(Stay(f"r{r}c{c}", t, None))
    paths.append(p)
t0 = time.process_time()
cf = find_conflicts(ci, paths)
t1 = time.process_time()
print("stays", sum(map(len, paths)), "conflicts", len(cf), "find_conflicts s", round(t1 - t0, 2))
t0 = time.process_time()
pp = path_problems(ci, [()] * 100, Execution(paths, {}))
t1 = time.process_time()
print("path_problems s", round(t1 - t0, 2), len(pp))

old_src = subprocess.run(["git", "show", "d997372:hybrid_sched/timed.py"], capture_output=True, text=True,
                         check=True).stdout
old = types.ModuleType("timed_d997372")
sys.modules["timed_d997372"] = old
exec(compile(old_src, "timed_d997372", "exec"), old.__dict__)
old_paths = [[old.Stay(s.node, s.arrive, s.depart) for s in p] for p in paths]
t0 = time.process_time()
cf_old = old.find_conflicts(ci, old_paths)
t1 = time.process_time()
print("baseline find_conflicts (d997372) s", round(t1 - t0, 2), "conflicts", len(cf_old))


def key(c):
    return (c.kind, c.agvs, c.node, c.edge, c.times)


print("same conflicts:", sorted(map(key, cf)) == sorted(map(key, cf_old)))
