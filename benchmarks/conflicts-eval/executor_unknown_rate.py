"""How often executed rule/ls plans end unknown on the property test's instances.

Run from this folder: ``nice -n 10 python executor_unknown_rate.py 60`` (the number of instances).
"""

import collections
import importlib.util
import json
import sys
import warnings

from hypothesis import HealthCheck, given, settings

from solvers.base import Budget
from solvers.registry import get_solver

warnings.filterwarnings("ignore")
spec = importlib.util.spec_from_file_location("t", "../../tests/hybrid_sched/test_conflicts_eval.py")
t = importlib.util.module_from_spec(spec)
spec.loader.exec_module(t)
cnt: collections.Counter = collections.Counter()
bad: list = []


@settings(max_examples=int(sys.argv[1]), deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(t._avoid_instances())
def run(case):
    doc, ci = case
    for name in ("rule", "ls"):
        sol = get_solver(name).solve(ci, Budget(time_limit_s=10.0, iterations=30, deterministic=True), 0)
        cnt[(name, sol.status)] += 1
        if sol.status == "unknown" and len(bad) < 3:
            bad.append(doc)


run()
print(cnt)
for d in bad:
    print(json.dumps(d))
