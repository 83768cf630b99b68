"""Round robin, Thompson sampling and the learned selector on the same files and seeds, in one invocation.

    python benchmarks/lns-guidance/compare.py --time-limit 10 --seeds 0 1 --out RESULTS.jsonl FILES/FOLDERS...

Each (file, seed) runs the hybrid's search without a policy
(:func:`solvers.guidance_train.run_search`: the rule, the local-search
portfolio, LNS moves with the selector and local-search turns) once per
selector, the selectors in an order rotated per pair (so that a drift of
the machine's load does not favour one). One JSON line per run is appended
to ``--out`` as it goes (a rerun skips runs already there). OR-Tools is
imported once before the first run. Then the summary (``--summary``,
markdown): per selector against the round robin, the geometric mean of the
objective ratios, wins / ties / losses, and the two-sided Wilcoxon
signed-rank p over the pairs (scipy; ties within 1e-9 relative dropped).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from hybrid_sched.instance import load_instance
from solvers.guidance import SELECTORS
from solvers.guidance_train import run_search, tuning_files

PORTFOLIO = "portfolio"
"""Not a selector: the unmodified ``solvers.portfolio.SearchPortfolio`` (its own LNS loop)."""
NO_LNS = "portfolio-nolns"
"""Not a selector: ``SearchPortfolio(lns_min_limit_s=solvers.portfolio.LNS_MIN_LIMIT_S)``, as the ``hybrid`` solver
runs it: no LNS under that limit, local search takes the time."""


def run_portfolio(ci, time_limit_s: float, seed: int, no_lns: bool = False):
    """:func:`run_search` with the portfolio's own LNS loop (or none) instead of :func:`solvers.lns.search`."""
    import numpy as np

    from solvers.base import Budget
    from solvers.incumbent import Incumbent
    from solvers.portfolio import LNS_MIN_LIMIT_S, SearchPortfolio
    from solvers.rule import dispatch_shortest_first

    budget = Budget(time_limit_s=time_limit_s)
    best = Incumbent()
    rule = dispatch_shortest_first(ci, deadline=budget.deadline)
    best.offer(ci, rule, "rule")
    portfolio = SearchPortfolio(lns_min_limit_s=LNS_MIN_LIMIT_S if no_lns else 0.0)
    stats: dict = {"errors": []}
    stats.update(portfolio.new_stats())
    portfolio.start(ci, budget)
    portfolio.run(ci, budget, seed, best, stats, lambda stage: None, [rule], rng=np.random.default_rng(seed))
    return best, stats


def summarise(rows: list[dict], selectors=SELECTORS, baseline: str = "round-robin") -> str:
    """Markdown table of each selector against ``baseline`` over the (file, seed) pairs both ran."""
    from scipy.stats import wilcoxon

    by = {}
    for r in rows:
        by.setdefault((r["file"], r["seed"]), {})[r["selector"]] = r
    lines = [f"pairs (file x seed) with every selector: {sum(len(v) == len(selectors) for v in by.values())}", "",
             "| selector | vs | pairs | geo-mean ratio | wins | ties | losses | Wilcoxon p | mean LNS moves |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    pairs_to = [(s, baseline) for s in selectors if s != baseline]
    if baseline == "round-robin" and "thompson" in selectors and "learned" in selectors:
        pairs_to.append(("learned", "thompson"))
    for sel, base in pairs_to:
        ratios, diffs, moves = [], [], []
        for v in by.values():
            if sel in v and base in v and v[sel]["valid"] and v[base]["valid"]:
                a, b = v[sel]["objective"], v[base]["objective"]
                ratios.append(a / b if b > 0 else 1.0)
                diffs.append(0.0 if abs(a - b) <= 1e-9 * max(1.0, abs(b)) else a - b)
                moves.append(v[sel]["lns_tries"])
        if not ratios:
            continue
        geo = math.exp(sum(math.log(max(x, 1e-12)) for x in ratios) / len(ratios))
        wins, losses = sum(d < 0 for d in diffs), sum(d > 0 for d in diffs)
        nonzero = [d for d in diffs if d != 0]
        p = wilcoxon(nonzero).pvalue if len(nonzero) >= 1 else 1.0
        lines.append(f"| {sel} | {base} | {len(ratios)} | {geo:.5f} | {wins} | {len(diffs) - wins - losses} | "
                     f"{losses} | {p:.3g} | {sum(moves) / len(moves):.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--time-limit", type=float, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--selectors", nargs="+", default=list(SELECTORS), choices=SELECTORS + (PORTFOLIO, NO_LNS))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--summary", type=Path)
    ap.add_argument("--min-tasks", type=int, default=15)
    ap.add_argument("--allow-test", action="store_true", help="report on instances/test (never used for tuning)")
    args = ap.parse_args(argv)
    if args.allow_test:
        files = [f for p in map(Path, args.paths) for f in (sorted(p.glob("*.json")) if p.is_dir() else [p])]
    else:
        files = tuning_files(args.paths)
    done = set()
    rows = []
    if args.out.exists():
        rows = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
        done = {(r["file"], r["seed"], r["selector"]) for r in rows}
    import ortools.sat.python.cp_model  # noqa: F401  (once, before any timed run)

    with args.out.open("a") as out:
        for k, path in enumerate(files):
            ci = load_instance(path)
            if ci.num_tasks < args.min_tasks or ci.num_agvs < 2:
                continue
            for seed in args.seeds:
                shift = (k + seed) % len(args.selectors)
                for sel in args.selectors[shift:] + args.selectors[:shift]:
                    if (str(path), seed, sel) in done:
                        continue
                    start = time.monotonic()
                    if sel in (PORTFOLIO, NO_LNS):
                        best, stats = run_portfolio(ci, args.time_limit, seed, sel == NO_LNS)
                    else:
                        best, stats = run_search(ci, args.time_limit, seed, selector=sel)
                    row = {"file": str(path), "seed": seed, "selector": sel, "time_limit_s": args.time_limit,
                           "objective": best.ev.objective, "valid": bool(best.ev.is_valid),
                           "violations": len(best.ev.violations), "wall_s": round(time.monotonic() - start, 3),
                           "lns_tries": stats.get("lns_final", {}).get("tries", 0),
                           "lns": stats.get("lns"), "load1": round(os.getloadavg()[0], 2)}
                    rows.append(row)
                    out.write(json.dumps(row) + "\n")
                    out.flush()
                    print(f"{path.name} seed {seed} {sel}: {best.ev.objective:.3f} ({row['lns_tries']} moves)",
                          file=sys.stderr, flush=True)
    baseline = next((b for b in (NO_LNS, PORTFOLIO) if b in args.selectors), "round-robin")
    text = summarise(rows, args.selectors, baseline)
    print(text)
    if args.summary is not None:
        args.summary.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
