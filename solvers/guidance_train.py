"""Log LNS sub-solves on tuning instances and fit the model of :class:`solvers.guidance.Learned`.

``python -m solvers.guidance_train --log LOG.jsonl --model solvers/models/lns_guidance.json
instances/medium instances/paper ...`` runs, per instance file and seed, the
search of the hybrid without a policy (the shortest-distance-first rule,
the local-search portfolio, then LNS moves and local-search turns,
:class:`GuidedPortfolio`) with arms drawn uniformly at random
(:class:`Uniform`), and appends one JSON line per finished sub-solve to the
log as it goes (the candidate's features, the gain, the seconds, the
reward) and one ``done`` line per (file, seed); a rerun skips the pairs
already done (resumable). Then it fits a ridge regression of ``log1p`` of
the reward on the features (:func:`fit_log`), reports its held-out quality (files split
by name) on stderr and writes the model as JSON.

Files under ``instances/test/`` are refused: the held-out suites are for
reporting only.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from solvers.base import Budget
from solvers.guidance import FEATURE_NAMES, Arm, Context, fit_ridge, level_arms
from solvers.incumbent import Incumbent
from solvers.lns import STRATEGIES
from solvers.portfolio import SearchPortfolio

logger = logging.getLogger(__name__)


class Uniform:
    """Arms (strategy x size) drawn uniformly at random: the logging policy, so that every arm is seen."""

    name = "uniform"

    def __init__(self, strategies, num_agvs: int) -> None:
        self.arms = level_arms(strategies, num_agvs)

    def choose(self, ctx: Context, rng: np.random.Generator) -> Arm:
        return self.arms[int(rng.integers(len(self.arms)))]

    def update(self, arm: Arm, reward: float) -> None:
        pass

    def skip(self, arm: Arm) -> None:
        pass

    def exhausted(self, skips: int) -> bool:
        return skips > 8 * len(self.arms)


class GuidedPortfolio(SearchPortfolio):
    """:class:`solvers.portfolio.SearchPortfolio` with a named LNS ``selector`` and a per-move ``log`` (both
    passed to :func:`solvers.lns.search`; ``selector`` a name of :data:`solvers.guidance.SELECTORS` or a
    callable ``(ci) -> Selector``)."""

    def __init__(self, selector="round-robin", log=None, **kwargs) -> None:
        super().__init__(selector=selector, log=log, **kwargs)


def run_search(ci: CompiledInstance, time_limit_s: float, seed: int, selector="round-robin", log=None,
               deterministic: bool = False, iterations: int | None = None) -> tuple[Incumbent, dict]:
    """The hybrid's search without a policy (rule start, portfolio, LNS with ``selector``); the incumbent, stats."""
    from solvers.rule import dispatch_shortest_first

    budget = Budget(time_limit_s=time_limit_s, deterministic=deterministic, iterations=iterations)
    best = Incumbent()
    rule = dispatch_shortest_first(ci, deadline=budget.deadline)
    best.offer(ci, rule, "rule")
    stats: dict = {"errors": []}
    portfolio = GuidedPortfolio(selector=selector, log=log)
    stats.update(portfolio.new_stats())
    portfolio.start(ci, budget)
    portfolio.run(ci, budget, seed, best, stats, lambda stage: None, [rule], rng=np.random.default_rng(seed))
    return best, stats


def tuning_files(paths: list[str]) -> list[Path]:
    """The instance files under ``paths`` (files or folders), refusing ``instances/test``."""
    files: list[Path] = []
    for p in map(Path, paths):
        if "/instances/test/" in p.resolve().as_posix() + "/":
            raise SystemExit(f"guidance_train: {p}: instances/test is held out (reporting only)")
        files.extend(sorted(p.glob("*.json")) if p.is_dir() else [p])
    return files


def collect(files: list[Path], seeds: list[int], time_limit_s: float, log_path: Path, min_tasks: int) -> None:
    """Append sub-solves of :class:`Uniform` searches to ``log_path`` (one ``done`` line per file and seed)."""
    from hybrid_sched.instance import load_instance

    done = set()
    if log_path.exists():
        for line in log_path.read_text(encoding="utf-8").splitlines():
            row = json.loads(line)
            if row.get("done"):
                done.add((row["file"], row["seed"]))
    import ortools.sat.python.cp_model  # noqa: F401  (imported once, before any timed search)

    with log_path.open("a", encoding="utf-8") as out:
        for path in files:
            ci = load_instance(path)
            if ci.num_tasks < min_tasks or ci.num_agvs < 2:
                continue
            for seed in seeds:
                if (str(path), seed) in done:
                    continue

                def log(row, path=path, seed=seed, ci=ci):
                    row.update(file=str(path), seed=seed, n=ci.num_tasks, m=ci.num_agvs)
                    out.write(json.dumps(row) + "\n")

                start = time.monotonic()
                best, stats = run_search(ci, time_limit_s, seed, selector=lambda c: Uniform(STRATEGIES, c.num_agvs),
                                         log=log)
                out.write(json.dumps({"done": True, "file": str(path), "seed": seed,
                                      "objective": best.ev.objective, "wall_s": round(time.monotonic() - start, 3),
                                      "tries": stats.get("lns_final", {}).get("tries", 0)}) + "\n")
                out.flush()
                print(f"{path.name} seed {seed}: {stats.get('lns_final', {}).get('tries', 0)} sub-solves, "
                      f"objective {best.ev.objective:.3f}", file=sys.stderr, flush=True)


def read_log(log_path: Path) -> tuple[np.ndarray, np.ndarray, list[str], list[tuple]]:
    """Features, rewards, files and (file, seed) runs of the sub-solves in the log."""
    xs, ys, groups, runs = [], [], [], []
    for line in log_path.read_text(encoding="utf-8").splitlines():
        row = json.loads(line)
        if row.get("done"):
            continue
        if len(row["features"]) != len(FEATURE_NAMES):
            raise SystemExit(f"guidance_train: {log_path}: a row has {len(row['features'])} features, "
                             f"expected {len(FEATURE_NAMES)} (a log of another feature set)")
        xs.append(row["features"])
        ys.append(row["reward"])
        groups.append(row["file"])
        runs.append((row["file"], row.get("seed")))
    return np.asarray(xs, dtype=float), np.asarray(ys, dtype=float), groups, runs


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Rank correlation (ties by order; enough for a report)."""
    if len(a) < 3:
        return math.nan
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def fit_log(x: np.ndarray, y: np.ndarray, groups: list[str], alpha: float = 10.0, meta: dict | None = None,
            runs: list | None = None):
    """Ridge model of ``log1p(reward)``; its held-out quality (every third file held out) in its meta.

    The rewards are heavy-tailed (most moves gain nothing, a few early ones a lot), and the
    selector needs a ranking of candidates, not a mean: ``log1p`` keeps the order and tames the
    tail (on the first log its held-out rank correlation within a run was 0.02-0.33 against
    -0.00-0.16 for the clipped reward). ``runs`` (one key per row, e.g. (file, seed)) gives the
    within-run figures: the mean rank correlation of prediction and reward in a run, and the
    share of accepted moves among the predicted top 30 % of a run against all of its moves.
    """
    target = np.log1p(np.maximum(y, 0.0))
    names = sorted(set(groups))
    held = {g for k, g in enumerate(names) if k % 3 == 2}
    test = np.asarray([g in held for g in groups])
    info = dict(meta or {}, rows=int(len(y)), files=len(names), target="log1p(reward)", alpha=alpha)
    if test.any() and (~test).any():
        trial = fit_ridge(x[~test], target[~test], alpha)
        pred = trial.predict(x)
        info["heldout_rows"] = int(test.sum())
        info["heldout_spearman"] = round(spearman(pred[test], y[test]), 4)
        if runs is not None:
            by: dict = {}
            for i in np.flatnonzero(test):
                by.setdefault(runs[i], []).append(i)
            rho, top_acc, all_acc = [], [], []
            for idx in by.values():
                if len(idx) < 5:
                    continue
                p, r = pred[idx], y[idx]
                if r.max() > 0:
                    rho.append(spearman(p, r))
                top = p >= np.percentile(p, 70)
                top_acc.append(float((r[top] > 0).mean()))
                all_acc.append(float((r > 0).mean()))
            if rho:
                info["heldout_within_run_spearman"] = round(float(np.nanmean(rho)), 4)
            if top_acc:
                info["heldout_top30_accept"] = round(float(np.mean(top_acc)), 4)
                info["heldout_all_accept"] = round(float(np.mean(all_acc)), 4)
    return fit_ridge(x, target, alpha, info)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m solvers.guidance_train", description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", help="instance files or folders (tuning suites; not instances/test)")
    ap.add_argument("--log", required=True, type=Path, help="JSONL log of sub-solves (appended; resumable)")
    ap.add_argument("--model", type=Path, help="where to write the fitted model (JSON); none: log only")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--time-limit", type=float, default=10.0, help="seconds per search")
    ap.add_argument("--min-tasks", type=int, default=15, help="files with fewer tasks are skipped (no LNS there)")
    ap.add_argument("--alpha", type=float, default=10.0, help="ridge penalty")
    args = ap.parse_args(argv)
    if args.paths:
        collect(tuning_files(args.paths), args.seeds, args.time_limit, args.log, args.min_tasks)
    if args.model is not None:
        x, y, groups, runs = read_log(args.log)
        if len(y) < 10:
            print(f"guidance_train: {args.log}: {len(y)} sub-solves, too few to fit", file=sys.stderr)
            return 2
        model = fit_log(x, y, groups, args.alpha, {"log": str(args.log)}, runs)
        args.model.parent.mkdir(parents=True, exist_ok=True)
        args.model.write_text(json.dumps(model.to_json(), indent=1) + "\n", encoding="utf-8")
        print(json.dumps(model.meta), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
