"""Diagnosis of the repro (run at bf64625, before the fix, 2026-12-17 12:40 UTC, load 1.0-2.6):
the circuit model of cpsat alone, 2 s limit, under `ulimit -v 3000000; timeout 12`.

    python benchmarks/exact-bounds/diagnose/circuit_variants.py tests/data/repro/hard-balance-8-tasks.json MODE

MODE words: w1 (one worker), nolns, baloff / balsoft (balance mode changed), nomu (mu = 0: no range
penalty). Then: w1, nolns, baloff, balsoft all ran into the 12 s timeout (and 3 GB cap); nomu returned
FEASIBLE in 2.0 s at 115 MB. gdb on a hung run showed CpModelPresolver::PropagateAndReduceLinMax ->
PresolveContext::DomainSuperSetOf -> Domain::AdditionWith in an LNS worker. After the fix (the model
builds the max over a variable), this script needs `solvers.cpsat_circuit.CircuitModel` in place of
`cpsat._Model`.
"""
import dataclasses
import math
import resource
import sys
import time

from ortools.sat.python import cp_model

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import read_instance
from solvers.cpsat_circuit import CircuitModel
from solvers.rule import dispatch_shortest_first

inst = read_instance(sys.argv[1])
mode = sys.argv[2]
if "baloff" in mode:
    inst = dataclasses.replace(inst, constraints=dataclasses.replace(inst.constraints, balance="off"))
if "balsoft" in mode:
    inst = dataclasses.replace(inst, constraints=dataclasses.replace(inst.constraints, balance="soft"))
if "nomu" in mode:
    inst = dataclasses.replace(inst, constraints=dataclasses.replace(inst.constraints, mu=0.0))
ci = compile_instance(inst)
r = dispatch_shortest_first(ci)
ev = evaluate(ci, r)
inc = ev.objective if ev.is_valid else math.inf
m = CircuitModel(ci, inc, True, True, None)
m.hint(ev.routes)
s = cp_model.CpSolver()
s.parameters.max_time_in_seconds = 2.0
s.parameters.num_workers = 1 if "w1" in mode else 2
if "nolns" in mode:
    s.parameters.use_lns = False
t0 = time.monotonic()
code = s.solve(m.model)
print(mode, s.status_name(code), s.objective_value/m.q if code in (2,4) else None, time.monotonic() - t0,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, "MB")
