"""The `rl` solver at its defaults, greedy decoding and the rule, against the proven optima of a suite.

``python -m rl.eval_suite SUITE_DIR [--model DIR_OR_STEM ...] [--time-limit 2] [--out FILE.csv]``
runs, on every instance of ``SUITE_DIR`` that has a proven optimum in its ``optima.csv``:
``RlSolver`` (default samples, starts and augmentations) with a ``--time-limit`` budget, the same
with range masks (``rl_rangemask``: ``range_masks=True``; ``--no-rangemask`` skips it), the plain greedy rollout of the
same model, the better of it and the greedy rollout with the feasibility masks on range-limited
instances (``greedy_masked``: ``rl_rangemask``'s two greedy rollouts), the greedy multi-start batch
alone (no samples; as ``RlSolver`` runs it) and the ``rule`` solver. Every objective comes from
the evaluator; a plan that breaks a hard constraint counts as worse than any valid one
(``plan_key``). Per
model it prints one JSON line of summary figures: mean gap to the optimum (``(F - F*) / F*``)
of each method, the share of instances where ``rl`` is worse than the rule, the worst gap, and
the process's load average. ``--out`` writes the per-instance rows as CSV. Several ``--model``
values are measured in one invocation, instance by instance in turn, so they share the load.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path


def _rows(model: Path | None, instances, optima, time_limit: float, seed: int, samples: int | None = None,
          rangemask: bool = True):
    from hybrid_sched.evaluator import evaluate, plan_key
    from rl.decode import decode
    from rl.np_policy import load_policy
    from rl.solver import DEFAULT_CHECKPOINT, RlSolver
    from solvers import Budget
    from solvers.rule import dispatch_shortest_first

    stem = model or DEFAULT_CHECKPOINT
    agent, cfg = load_policy(stem)
    extra = {} if samples is None else {"samples": samples}
    solver = RlSolver(checkpoint=stem, **extra)
    ranged_solver = RlSolver(checkpoint=stem, range_masks=True, **extra)
    masked_cfg = dataclasses.replace(cfg, feasibility_masks=True, range_mask=True)
    for ci in instances:
        opt = optima[ci.instance.name]
        rule = evaluate(ci, dispatch_shortest_first(ci))
        t0 = time.perf_counter()
        sol = solver.solve(ci, Budget(time_limit_s=time_limit), seed=seed)
        wall = time.perf_counter() - t0
        if rangemask:
            t0 = time.perf_counter()
            sol_ranged = ranged_solver.solve(ci, Budget(time_limit_s=time_limit), seed=seed)
            wall_ranged = time.perf_counter() - t0
        greedy = decode(agent, [ci], cfg, greedy=True)[0]
        ranged = any(math.isfinite(float(d)) for d in ci.max_distance)
        greedy_masked = decode(agent, [ci], masked_cfg, greedy=True)[0] if ranged else greedy
        if (greedy.violations, greedy.objective) < (greedy_masked.violations, greedy_masked.objective):
            greedy_masked = greedy  # the rl solver's greedy on range-limited instances: the better of the two
        multi = decode(agent, [ci], cfg, greedy=True, starts=min(solver.starts, ci.num_tasks),
                       augments=solver.augments)[0]
        ev = sol.evaluation
        row = {"model": str(stem), "instance": ci.instance.name, "optimum": opt,
               "rl": ev.objective, "rl_violations": len(ev.violations), "rl_status": sol.status,
               "rl_wall_s": round(wall, 3), "rl_samples_run": sol.stats.get("samples_run")}
        if rangemask:
            row.update({"rl_rangemask": sol_ranged.evaluation.objective,
                        "rl_rangemask_violations": len(sol_ranged.evaluation.violations),
                        "rl_rangemask_wall_s": round(wall_ranged, 3)})
        yield {**row, "range_limited": ranged,
               "greedy": greedy.objective, "greedy_violations": greedy.violations,
               "greedy_masked": greedy_masked.objective, "greedy_masked_violations": greedy_masked.violations,
               "multi_start": multi.objective, "multi_start_violations": multi.violations,
               "rule": rule.objective, "rule_violations": len(rule.violations),
               "rl_worse_than_rule": plan_key(ev) > plan_key(rule)}


def summarize(rows: list[dict]) -> dict:
    """Mean gaps to the optimum, share worse than the rule, worst gaps (plans with violations excluded from
    gaps and counted apart)."""
    out: dict = {"instances": len(rows)}
    for key in ("rl", "rl_rangemask", "greedy", "greedy_masked", "multi_start", "rule"):
        if rows and f"{key}_violations" not in rows[0]:
            continue  # rows of an earlier version (rl.eval_suite's CSV files of benchmarks/)
        ok = [r for r in rows if not r[f"{key}_violations"]]
        gaps = [(r[key] - r["optimum"]) / r["optimum"] for r in ok if r["optimum"] > 0]
        out[f"{key}/mean_gap"] = round(sum(gaps) / len(gaps), 5) if gaps else None
        out[f"{key}/max_gap"] = round(max(gaps), 5) if gaps else None
        out[f"{key}/with_violations"] = len(rows) - len(ok)
    worse = sum(bool(r["rl_worse_than_rule"]) for r in rows)
    out["rl/worse_than_rule"] = worse
    out["rl/share_worse_than_rule"] = round(worse / len(rows), 4) if rows else None
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rl.eval_suite``."""
    p = argparse.ArgumentParser(prog="python -m rl.eval_suite", description=__doc__.splitlines()[0])
    p.add_argument("suite", help="folder of instance files with an optima.csv")
    p.add_argument("--model", action="append", default=None, help="checkpoint stem or train run folder "
                   "(repeatable; default the shipped model)")
    p.add_argument("--time-limit", type=float, default=2.0, help="the rl solver's budget per instance (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--samples", type=int, default=None, help="the rl solver's samples (default: its default)")
    p.add_argument("--out", help="per-instance rows as CSV")
    p.add_argument("--no-rangemask", action="store_true", help="skip the rl solver with range masks")
    a = p.parse_args(argv)

    from hybrid_sched.instance import load_instance
    from hybrid_sched.references import read_optima
    from rl.checkpoint import resolve_model

    folder = Path(a.suite)
    optima = read_optima(folder / "optima.csv")
    files = sorted(q for q in folder.glob("*.json") if not q.name.endswith(".expected.json"))
    instances = [ci for ci in (load_instance(f) for f in files) if ci.instance.name in optima]
    models = [resolve_model(m) for m in a.model] if a.model else [None]
    load0 = os.getloadavg()
    all_rows = []
    gens = [_rows(m, instances, optima, a.time_limit, a.seed, a.samples, not a.no_rangemask) for m in models]
    for _ in instances:  # the models in turn on each instance, so that they share the load
        for g in gens:
            all_rows.append(next(g))
    for m in models:
        rows = [r for r in all_rows if r["model"] == str(m or all_rows[0]["model"])]
        print(json.dumps({"suite": str(folder), "model": rows[0]["model"] if rows else str(m),
                          "time_limit_s": a.time_limit, "samples": a.samples or "default", **summarize(rows),
                          "loadavg_start": [round(x, 2) for x in load0],
                          "loadavg_end": [round(x, 2) for x in os.getloadavg()]}))
    if a.out:
        with open(a.out, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(all_rows[0]))
            w.writeheader()
            w.writerows(all_rows)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
