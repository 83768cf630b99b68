"""Greedy and best-of-K policy against the rule baseline (and proven optima) on instance suites.

``python -m rl.compare [--model rl/models/default] [--samples 64] [--seed 0] SUITE_DIR...``
prints, per suite, the mean objective of the rule, of the greedy policy and
of the best of ``samples`` sampled schedules (plus the greedy one), the
relative difference of the means, the per-instance win/tie/loss count of greedy
against the rule, and the mean gap to the proven optima of
``SUITE_DIR/optima.csv`` where it exists. One JSON document on stdout; a
markdown table on stderr. Every objective comes from the evaluator.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

PAPER_FIGURES = ("mean_completion", "penalty", "mean_tardiness")
"""The paper's curves (ippo.md section 5): task completion time, penalty P, time deviation (tardiness)."""


def read_optima(folder: Path) -> dict[str, float]:
    """Proven optima by instance name from the suite's ``optima.csv`` ({} without one).

    Read by :func:`hybrid_sched.references.read_optima`, the one reader of reference tables.
    """
    from hybrid_sched.references import read_optima as read_table_optima

    table = Path(folder) / "optima.csv"
    return read_table_optima(table) if table.is_file() else {}


def compare_suite(agent, args, folder: Path, samples: int, seed: int) -> dict:
    """Figures of one suite (see the module docstring)."""
    from hybrid_sched.evaluator import evaluate
    from hybrid_sched.instance import load_instance
    from rl.decode import decode
    from solvers.rule import dispatch_shortest_first

    instances = [load_instance(p) for p in sorted(folder.glob("*.json"))]
    rule_ev = [evaluate(ci, dispatch_shortest_first(ci)) for ci in instances]
    rule = np.array([ev.objective for ev in rule_ev])
    greedy = decode(agent, instances, args.env_config(), greedy=True, samples=0, seed=seed)
    greedy_ev = [evaluate(ci, d.routes) for ci, d in zip(instances, greedy)]
    g = np.array([d.objective for d in greedy])
    out = {"suite": str(folder), "instances": len(instances), "rule_mean": float(rule.mean()),
           "greedy_mean": float(g.mean()), "greedy_vs_rule": float(g.mean() / rule.mean() - 1.0),
           "greedy_wins": int((g < rule - 1e-9).sum()), "greedy_ties": int((abs(g - rule) <= 1e-9).sum()),
           "greedy_losses": int((g > rule + 1e-9).sum()),
           "greedy_valid": int(sum(ev.is_valid for ev in greedy_ev))}
    for key in PAPER_FIGURES:  # the paper's three quantities, means over the suite
        out[f"rule_{key}"] = float(np.mean([ev.metrics[key] for ev in rule_ev]))
        out[f"greedy_{key}"] = float(np.mean([ev.metrics[key] for ev in greedy_ev]))
    best = g
    if samples:
        sampled = decode(agent, instances, args.env_config(), greedy=True, samples=samples, seed=seed)
        best = np.array([d.objective for d in sampled])
        out.update({f"best_of_{samples}_mean": float(best.mean()),
                    f"best_of_{samples}_vs_rule": float(best.mean() / rule.mean() - 1.0)})
    opt = read_optima(folder)
    pairs = [(i, opt[ci.instance.name]) for i, ci in enumerate(instances) if opt.get(ci.instance.name, 0) > 0]
    if pairs:
        idx, val = zip(*pairs)
        idx, val = np.array(idx), np.array(val)
        out["optima_known"] = len(pairs)
        out["rule_gap_to_optimum"] = float(np.mean(rule[idx] / val - 1.0))
        out["greedy_gap_to_optimum"] = float(np.mean(g[idx] / val - 1.0))
        if samples:
            out[f"best_of_{samples}_gap_to_optimum"] = float(np.mean(best[idx] / val - 1.0))
    return out


def _pct(x: float) -> str:
    return "n/a" if x is None or x != x else f"{x:+.1%}"


def ablation_table(folder: str | Path, arms: list[str]) -> str:
    """Markdown table of ablation arms from ``folder/ARM-{config.json,log.csv,compare.json}``.

    Per arm: its four improvement flags; the greedy validation ratio to the
    rule at its last logged validation (``log.csv``); greedy and best-of-K
    against the rule and the gaps to the proven optima (``compare.json``); the
    greedy means of the paper's three figures on the first suite; and the same
    three figures of the sampled training episodes of the last update.
    """
    folder = Path(folder)
    flags = ("structured_reward", "dynamic_penalty", "kl_correction", "global_state")
    head = ("| arm | structured reward | dynamic penalty | KL correction | global state | decisions "
            "| greedy val. / rule (last) | greedy vs rule: {s} | best-of-{k} vs rule: {s} "
            "| gap to optimum greedy / best-of-{k}: {g} | greedy on {p0}: completion / P / tardiness "
            "| training episodes, last update: completion / P / tardiness |")
    rows = []
    for arm in arms:
        cfg = json.loads((folder / f"{arm}-config.json").read_text(encoding="utf-8"))
        with open(folder / f"{arm}-log.csv", newline="", encoding="utf-8") as fh:
            log = list(csv.DictReader(fh))
        cmp_ = json.loads((folder / f"{arm}-compare.json").read_text(encoding="utf-8"))
        k, suites = cmp_["samples"], cmp_["suites"]
        val = [r for r in log if r.get("val/ratio_to_rule") not in ("", None)]
        last = log[-1]
        g = lambda r, key: float(r[key]) if r.get(key) not in ("", None) else float("nan")  # noqa: E731
        with_opt = [r for r in suites if "optima_known" in r]
        cells = [f"`{arm}`"] + ["on" if cfg[f] else "**off**" for f in flags] + [last["global_step"]]
        cells.append(f"{g(val[-1], 'val/ratio_to_rule'):.3f}" if val else "n/a")
        cells.append(" / ".join(_pct(r["greedy_vs_rule"]) for r in suites))
        cells.append(" / ".join(_pct(r.get(f"best_of_{k}_vs_rule")) for r in suites))
        cells.append("; ".join(f"{_pct(r['greedy_gap_to_optimum'])} / {_pct(r.get(f'best_of_{k}_gap_to_optimum'))}"
                               for r in with_opt))
        s0 = suites[0]
        cells.append(" / ".join(f"{s0[f'greedy_{key}']:.4g}" if f"greedy_{key}" in s0 else "n/a"
                                for key in PAPER_FIGURES))
        cells.append(" / ".join(f"{g(last, f'episode/{key}'):.4g}" for key in PAPER_FIGURES))
        rows.append("| " + " | ".join(cells) + " |")
        suite_names = "/".join(Path(r["suite"]).name for r in suites)
        gap_names = "; ".join(Path(r["suite"]).name for r in with_opt)
    s0 = suites[0]
    rule = ("| rule (shortest distance first) | | | | | | 1 | | | "
            + "; ".join(f"{_pct(r['rule_gap_to_optimum'])}" for r in with_opt) + " | "
            + " / ".join(f"{s0[f'rule_{key}']:.4g}" if f"rule_{key}" in s0 else "n/a" for key in PAPER_FIGURES)
            + " | |")
    header = head.format(s=suite_names, k=k, g=gap_names, p0=Path(s0["suite"]).name)
    return "\n".join([header, "|" + "---|" * (header.count("|") - 1), *rows, rule])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rl.compare", description=__doc__.splitlines()[0])
    p.add_argument("suites", nargs="*", help="folders of instance files")
    p.add_argument("--model", default=None, help="checkpoint stem (default: the shipped rl/models/default)")
    p.add_argument("--samples", type=int, default=64, help="sampled schedules per instance (best kept)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--ablation-table", metavar="DIR", default=None,
                   help="print the markdown table of the arms named by --arms from DIR/ARM-{config.json,log.csv,"
                        "compare.json} instead of comparing")
    p.add_argument("--arms", default="", help="comma-separated arm names for --ablation-table")
    a = p.parse_args(argv)
    if a.ablation_table:
        print(ablation_table(a.ablation_table, [x for x in a.arms.split(",") if x]))
        return 0
    if not a.suites:
        p.error("the following arguments are required: suites")
    import torch

    from rl.agent_io import load_agent
    from rl.solver import DEFAULT_CHECKPOINT

    torch.set_num_threads(a.threads)
    agent, args = load_agent(a.model or DEFAULT_CHECKPOINT)
    results = [compare_suite(agent, args, Path(s), a.samples, a.seed) for s in a.suites]
    print(json.dumps({"model": str(a.model or DEFAULT_CHECKPOINT), "samples": a.samples, "seed": a.seed,
                      "suites": results}, indent=1))
    k = a.samples
    print(f"| suite | n | rule mean | greedy mean | greedy vs rule | W/T/L | best-of-{k} vs rule | "
          f"gap to opt (rule / greedy / best-of-{k}) |", file=sys.stderr)
    print("|---|---|---|---|---|---|---|---|", file=sys.stderr)
    for r in results:
        gaps = "n/a"
        if "optima_known" in r:
            gaps = (f"{r['rule_gap_to_optimum']:+.1%} / {r['greedy_gap_to_optimum']:+.1%} / "
                    f"{r.get(f'best_of_{k}_gap_to_optimum', float('nan')):+.1%} ({r['optima_known']} known)")
        print(f"| {r['suite']} | {r['instances']} | {r['rule_mean']:.6g} | {r['greedy_mean']:.6g} | "
              f"{r['greedy_vs_rule']:+.1%} | {r['greedy_wins']}/{r['greedy_ties']}/{r['greedy_losses']} | "
              f"{r.get(f'best_of_{k}_vs_rule', float('nan')):+.1%} | {gaps} |", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
