"""Seconds from process start to the rule plan, by phase: ``PYTHONPATH=TREE python phases.py INSTANCE`` (from TREE).

The imports are made one phase at a time on purpose (each phase is timed), hence the late imports.
"""

import sys
import time

t0 = time.monotonic()
from hybrid_sched._platform import process_age_s  # noqa: E402  (imports the package: numpy, pydantic, schema)

age0 = process_age_s()
import hybrid_sched.cli  # noqa: E402, F401

t1 = time.monotonic()
from hybrid_sched.instance import load_instance  # noqa: E402

t2 = time.monotonic()
ci = load_instance(sys.argv[1])
t3 = time.monotonic()
from solvers import get_solver  # noqa: E402

solver = get_solver("hybrid")
t4 = time.monotonic()
from solvers.rule import dispatch_shortest_first  # noqa: E402

routes = dispatch_shortest_first(ci)
t5 = time.monotonic()
print(f"interp {age0:.3f} cli-import {t1 - t0:.3f} load-import {t2 - t1:.3f} load {t3 - t2:.3f} "
      f"solver-import {t4 - t3:.3f} rule {t5 - t4:.3f} total-age {process_age_s():.3f}")
print([m for m in ("scipy", "ortools", "torch", "osqp", "pydantic") if m in sys.modules])
