"""``PYTHONPATH=SNAPSHOT python benchmarks/hybrid-split/rerun_small04.py``: hybrid-nols and hybrid-rl-mip on
small-04 at 2 s, twice, printing status, objective, CP-SAT's full-solve record and why CP-SAT did not run."""

import time

import rl.hybrid as h
from hybrid_sched.instance import load_instance
from solvers.base import Budget

ci = load_instance("instances/small/small-04-wh12x16-t10a2-k2.json")
for _ in range(2):
    for cls in (h.HybridNoLsSolver, h.HybridRlMipSolver):
        t0 = time.monotonic()
        s = cls().solve(ci, Budget(time_limit_s=2.0), seed=0)
        print(cls.name, s.status, s.objective, s.stats.get("full"), round(time.monotonic() - t0, 2),
              s.stats.get("ortools_import_s"), s.stats.get("mip"))
