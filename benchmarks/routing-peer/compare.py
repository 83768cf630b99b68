"""Old and new routing (and rule, ls) on the same instances, one process, one cell at a time.

Usage: python benchmarks/routing-peer/compare.py OUT.jsonl T VARIANT[,VARIANT...] FILE...

Variants: ``old`` (the pickup/delivery pair model of commit fc96c80, copied to old_routing.py),
``new`` (solvers.routing defaults), ``new:key=value:...`` (RoutingSolver keyword overrides),
``rule``, ``ls``. Each line of OUT.jsonl: instance, variant, T, objective, status, runtime, stats subset.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import time
from pathlib import Path

from hybrid_sched.instance import load_instance
from solvers.base import Budget
from solvers.guard import solve_within

HERE = Path(__file__).resolve().parent


def _old():
    spec = importlib.util.spec_from_file_location("old_routing", HERE / "old_routing.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.RoutingSolver()


def make(variant: str):
    from solvers import get_solver
    from solvers.routing import RoutingSolver

    if variant == "old":
        return _old()
    if variant.startswith("new"):
        kw = {}
        for part in variant.split(":")[1:]:
            k, v = part.split("=")
            kw[k] = v if k in ("first_solution", "metaheuristic") else bool(int(v)) if k in (
                "disable_scheduling", "full_propagation") else float(v)
        return RoutingSolver(**kw)
    return get_solver(variant)


def main() -> None:
    out, t, variants, files = sys.argv[1], float(sys.argv[2]), sys.argv[3].split(","), sys.argv[4:]
    with open(out, "a") as fh:
        for f in files:
            for v in variants:
                ci = load_instance(f)
                solver = make(v)
                w0 = time.perf_counter()
                sol = solve_within(solver, ci, Budget(time_limit_s=t, workers=1), seed=0)
                wall = time.perf_counter() - w0
                keep = {k: sol.stats.get(k) for k in ("plan_from", "stop_reason", "solutions", "first_solution_s",
                                                      "routing_status", "search_s", "fallback", "first_solution")}
                rec = {"instance": Path(f).stem, "variant": v, "T": t, "objective": sol.objective,
                       "status": sol.status, "wall_s": round(wall, 3), "load1": os.getloadavg()[0], **keep}
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
