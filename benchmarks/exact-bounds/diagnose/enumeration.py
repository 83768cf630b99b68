"""Diagnosis of the repro (run at bf64625, before the fix, 2026-12-17 12:39 UTC, load 1.0):
routes per AGV of cpsat's enumeration, time and peak RSS.

    python benchmarks/exact-bounds/diagnose/enumeration.py tests/data/repro/hard-balance-8-tasks.json [INCUMBENT]

Printed then: 316, 306, 274 routes, 0.13 s for the three AGVs, 45 MB (no incumbent);
140, 151, 190 with incumbent 300.
"""
import math
import resource
import sys
import time

from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import read_instance
from solvers import cpsat_routes as cr

ci = compile_instance(read_instance(sys.argv[1]))
inc = float(sys.argv[2]) if len(sys.argv) > 2 else math.inf
t0 = time.monotonic()
for a in range(ci.num_agvs):
    try:
        cols = cr.enumerate_columns(ci, a, inc, lambda: time.monotonic() - t0 > 20, max_labels=10**7)
        print(a, len(cols), time.monotonic() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, "MB")
    except cr.TooManyLabels as e:
        print(a, "stopped", e, time.monotonic() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, "MB")
