"""First solutions of the one-node routing model against the rule plan: objective (evaluator) and seconds.

Usage: python benchmarks/routing-peer/first_solutions.py OUT.jsonl STRATEGY[,STRATEGY...] FILE...

Each strategy runs alone (``solution_limit = 1``, no local search after it, 60 s limit), on the model the
``routing`` solver builds (disable_scheduling as there). ``rule`` is the rule plan (the old start).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance
from solvers.routing_model import build_model
from solvers.rule import dispatch_shortest_first


def main() -> None:
    out, strategies, files = sys.argv[1], sys.argv[2].split(","), sys.argv[3:]
    with open(out, "a") as fh:
        for f in files:
            ci = load_instance(f)
            rule = evaluate(ci, dispatch_shortest_first(ci)).objective
            for s in strategies:
                model = build_model(ci)
                routing = model.routing
                params = pywrapcp.DefaultRoutingSearchParameters()
                params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, s)
                params.disable_scheduling_beware_this_may_degrade_performance = True
                params.solution_limit = 1
                params.time_limit.FromSeconds(60)
                t0 = time.perf_counter()
                found = routing.SolveWithParameters(params)
                secs = time.perf_counter() - t0
                obj = None if found is None else evaluate(
                    ci, model.decode(lambda i, a=found, r=routing: a.Value(r.NextVar(i)))).objective
                rec = {"instance": Path(f).stem, "strategy": s, "objective": obj, "rule_objective": rule,
                       "ratio_to_rule": None if obj is None else obj / rule, "seconds": round(secs, 3),
                       "load1": os.getloadavg()[0]}
                fh.write(json.dumps(rec) + "\n")
                print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
