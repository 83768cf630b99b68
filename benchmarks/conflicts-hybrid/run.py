"""Conflict-aware solvers against executing the orders of conflict-free solvers as they are.

For every instance of a suite (``constraints.conflicts: "avoid"``):

- ``rule``, ``routing``, ``ls`` *as they are*: each solves the instance's conflict-free copy
  (``conflicts: "off"``, the same data) within the time limit; its task orders are then executed
  (``hybrid_sched.execute.execute``) and scored (``evaluate_executed``);
- ``ls+exec``, ``hybrid``: the solver on the conflict-aware instance itself (orders executed by
  ``build_solution``; both keep the budget's last part for ``solvers.executed``, which scores plans
  through the executor).

One CSV row per (instance, solver): executed objective, ``execution_delay``, conflicts, status, the
conflict-free objective of the same orders, wall seconds of solve (+ execute for the first three).

Usage: python benchmarks/conflicts-hybrid/run.py SUITE_DIR --time-limit 10 [--seed 0] [--max-agvs M] > raw.csv
"""

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate, evaluate_executed
from hybrid_sched.execute import execute
from hybrid_sched.instance import read_instance
from solvers.base import Budget
from solvers.registry import get_solver

AS_THEY_ARE = ("rule", "routing", "ls")
AWARE = (("ls+exec", "ls"), ("hybrid", "hybrid"))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("suite", type=Path)
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-agvs", type=int, default=None, help="only instances with at most this many AGVs")
    args = p.parse_args()
    out = csv.writer(sys.stdout)
    out.writerow(["instance", "agvs", "tasks", "solver", "status", "executed_objective", "execution_delay",
                  "conflicts", "conflict_free_objective", "wall_s"])
    for path in sorted(args.suite.glob("*.json")):
        inst = read_instance(path)
        if args.max_agvs is not None and inst.num_agvs > args.max_agvs:
            continue
        ci = compile_instance(inst)
        off = compile_instance(dataclasses.replace(inst, constraints=dataclasses.replace(inst.constraints,
                                                                                           conflicts="off")))
        rows = []
        for name in AS_THEY_ARE:
            t = time.monotonic()
            sol = get_solver(name).solve(off, Budget(args.time_limit), seed=args.seed)
            routes = sol.routes
            ex = execute(ci, routes, seed=args.seed)
            ev = evaluate_executed(ci, routes, ex)
            status = "feasible" if ev.is_valid else "unknown"
            rows.append((name, status, ev, evaluate(ci, routes).objective, time.monotonic() - t))
        for label, name in AWARE:
            t = time.monotonic()
            sol = get_solver(name).solve(ci, Budget(args.time_limit), seed=args.seed)
            rows.append((label, sol.status, sol.evaluation, evaluate(ci, sol.routes).objective, time.monotonic() - t))
        for label, status, ev, free, wall in rows:
            out.writerow([inst.name, inst.num_agvs, inst.num_tasks, label, status, f"{ev.objective:.6g}",
                          f"{ev.metrics['execution_delay']:.6g}", ev.metrics["conflicts"], f"{free:.6g}",
                          f"{wall:.2f}"])
        sys.stdout.flush()


if __name__ == "__main__":
    main()
