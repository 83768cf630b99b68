"""LNS guidance: the selectors of solvers.guidance, the loop solvers.lns.search, the training tool."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import generate_instance, paper_config
from hybrid_sched.instance import parse_instance
from solvers.base import Budget
from solvers.guidance import (
    FEATURE_NAMES,
    SELECTORS,
    Arm,
    History,
    Learned,
    ModelError,
    RidgeModel,
    RoundRobin,
    Thompson,
    fit_ridge,
    level_arms,
    load_model,
    make_selector,
)
from solvers.guidance_train import GuidedPortfolio, fit_log, main, read_log, tuning_files
from solvers.incumbent import Incumbent
from solvers.lns import STRATEGIES, LnsContext, move_reward, search
from solvers.portfolio import SearchPortfolio
from solvers.rule import dispatch_shortest_first

FAR_S = 600.0  # a deadline that never comes: the iteration cap ends the search


@pytest.fixture(scope="module")
def ci():
    """The paper scenario with 18 tasks and 5 AGVs (LNS territory: more than 14 tasks)."""
    return compile_instance(parse_instance(generate_instance(paper_config(18, seed=7)), "<generated>"))


def _incumbent(ci) -> Incumbent:
    best = Incumbent()
    best.offer(ci, dispatch_shortest_first(ci), "rule")
    return best


def _search(ci, selector, seed: int, iterations: int = 4):
    best, stats = _incumbent(ci), {}
    budget = Budget(time_limit_s=FAR_S, iterations=iterations, deterministic=True, workers=1)
    reason = search(ci, budget, seed, best, stats, np.random.default_rng(seed), selector=selector, slice_s=0.2)
    return best, stats, reason


class _ConstantContext:
    """A context whose candidates the tests do not need (round robin and Thompson never propose)."""

    def __init__(self, m: int) -> None:
        self.history, self.num_agvs = History(), m

    def propose(self, arm):
        raise AssertionError("this selector should not build candidates")


def test_round_robin_is_the_portfolio_loop(ci):
    """GuidedPortfolio with the round robin makes the same moves as SearchPortfolio's own LNS loop."""
    results = []
    for portfolio in (SearchPortfolio(ls=False), GuidedPortfolio(selector="round-robin", ls=False)):
        budget = Budget(time_limit_s=2.0, deadline=time.monotonic() + FAR_S, iterations=5, deterministic=True,
                        workers=1)
        best, stats = _incumbent(ci), {"errors": []}
        stats.update(portfolio.new_stats())
        portfolio.lns(ci, budget, 3, best, stats, None, np.random.default_rng(3), None, lambda stage: None)
        results.append((best.routes, stats["lns"], stats["lns_final"]))
    assert results[0] == results[1]
    assert sum(r["tries"] for r in results[0][1].values()) == 5


@pytest.mark.parametrize("name", SELECTORS)
def test_same_seed_same_plan(ci, name):
    """Under Budget.deterministic every selector gives the same plan for the same seed, never worse than its start."""
    first, stats, reason = _search(ci, name, seed=5)
    again, _, _ = _search(ci, name, seed=5)
    assert first.routes == again.routes
    assert reason == "iterations" and stats["lns_final"]["tries"] == 4 and stats["lns_selector"] == name
    assert first.ev.objective <= evaluate(ci, dispatch_shortest_first(ci)).objective
    assert first.ev.objective == evaluate(ci, first.routes).objective


def test_search_log_rows_match_the_moves(ci):
    """The training log gets one row per finished move, with the feature vector and the reward of the move."""
    rows = []
    best, stats = _incumbent(ci), {}
    start = best.ev.objective
    budget = Budget(time_limit_s=FAR_S, iterations=3, deterministic=True, workers=1)
    search(ci, budget, 1, best, stats, np.random.default_rng(1), selector="thompson", slice_s=0.2, log=rows.append)
    assert [r["move"] for r in rows] == [1, 2, 3]
    assert all(len(r["features"]) == len(FEATURE_NAMES) for r in rows)
    assert all(r["reward"] == move_reward(r["gain"], r["before"], r["slice_s"]) for r in rows)
    assert math.isclose(sum(r["gain"] for r in rows if r["gain"] > 1e-9), start - best.ev.objective, rel_tol=1e-9,
                        abs_tol=1e-6)


def test_move_reward_is_percent_per_second():
    """A gain of 1 on an objective of 200 in half a second is 1 % per second."""
    assert move_reward(1.0, 200.0, 0.5) == pytest.approx(1.0)
    assert move_reward(0.0, 200.0, 0.5) == 0.0


def test_round_robin_grows_after_failures():
    """The round robin takes the strategies in turn and grows by one AGV and two tasks after 2 x k failures."""
    rr = RoundRobin(STRATEGIES, agvs=2, free=8, num_agvs=5, max_free=12)
    ctx, rng = _ConstantContext(5), np.random.default_rng(0)
    arms = [rr.choose(ctx, rng) for _ in range(3)]
    assert [a.strategy for a in arms] == list(STRATEGIES)
    for arm in arms * 2:
        rr.update(arm, 0.0)
    assert rr.choose(ctx, rng) == Arm(STRATEGIES[0], 3, 10)
    rr.update(arms[0], 1.0)  # a gain resets the count of failures
    for arm in arms * 2:
        rr.update(arm, 0.0)
    assert rr.choose(ctx, rng) == Arm(STRATEGIES[1], 4, 12)


def test_thompson_settles_on_the_best_arm():
    """With one arm paying 1 and the others 0, Thompson sampling chooses that arm most of the time."""
    ts = Thompson(STRATEGIES, num_agvs=5)
    good = ts.arms[7]
    ctx, rng = _ConstantContext(5), np.random.default_rng(0)
    picks = []
    for _ in range(300):
        arm = ts.choose(ctx, rng)
        picks.append(arm)
        ts.update(arm, 1.0 + 0.1 * rng.standard_normal() if arm == good else 0.1 * rng.standard_normal())
    assert sum(a == good for a in picks[-100:]) >= 80
    assert len(set(picks)) == len(ts.arms)  # every arm was tried


def test_learned_takes_the_predicted_best(ci):
    """With epsilon 0, the learned selector takes the candidate the model scores highest."""
    w = np.zeros(len(FEATURE_NAMES))
    w[FEATURE_NAMES.index("is_latest")] = 1.0
    w[FEATURE_NAMES.index("freed_12")] = 0.5
    model = RidgeModel(FEATURE_NAMES, np.zeros(len(w)), np.ones(len(w)), w, 0.0)
    sel = Learned(STRATEGIES, ci.num_agvs, model, epsilon=0.0)
    ctx = LnsContext(ci, _incumbent(ci), None, np.random.default_rng(0), History())
    choice = sel.choose(ctx, np.random.default_rng(0))
    assert choice.arm.strategy == "latest" and choice.arm.free == 12
    assert choice.features[FEATURE_NAMES.index("is_latest")] == 1.0


def test_features_describe_the_neighbourhood(ci):
    """The share of tasks freed, the makespan AGV and the strategy one-hot follow from the candidate."""
    best = _incumbent(ci)
    ctx = LnsContext(ci, best, None, np.random.default_rng(0), History())
    cand = ctx.propose(Arm("latest", 2, 6))
    f = dict(zip(FEATURE_NAMES, cand.features))
    freed = sum(len(best.routes[a]) - cand.keep[a] for a in cand.agvs)
    assert f["free_share"] == pytest.approx(freed / ci.num_tasks)
    assert f["has_makespan_agv"] == 1.0  # "latest" takes the AGV finishing last
    assert (f["is_confidence"], f["is_latest"], f["is_random"]) == (0.0, 1.0, 0.0)
    assert f["latest*free_share"] == f["free_share"] and f["random*free_share"] == 0.0


def test_model_json_round_trip_and_refusals(tmp_path):
    """A fitted model survives JSON; a file of another feature set or with bad numbers is refused by field."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal((200, len(FEATURE_NAMES)))
    y = 2.0 * x[:, 3] - x[:, 5] + 0.01 * rng.standard_normal(200)
    model = fit_ridge(x, y, alpha=0.1)
    assert np.corrcoef(model.predict(x), y)[0, 1] > 0.99
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model.to_json()))
    back = load_model(path)
    assert np.allclose(back.predict(x), model.predict(x))
    doc = model.to_json()
    bad = dict(doc, feature_names=doc["feature_names"][:-1])
    with pytest.raises(ModelError, match="feature_names"):
        RidgeModel.from_json(bad, "m.json")
    with pytest.raises(ModelError, match="scale"):
        RidgeModel.from_json(dict(doc, scale=[0.0] * len(FEATURE_NAMES)), "m.json")
    with pytest.raises(ModelError, match="intercept"):
        RidgeModel.from_json(dict(doc, intercept=float("nan")), "m.json")
    path.write_text("{")
    with pytest.raises(ModelError, match="line 1"):
        load_model(path)


def test_shipped_model_loads():
    """The model shipped with the package fits the current features and was fitted on logged sub-solves."""
    model = load_model()
    assert model.feature_names == FEATURE_NAMES and model.meta["rows"] > 100
    assert make_selector("learned", STRATEGIES, 5, 2, 8, 12).model.weights.shape == (len(FEATURE_NAMES),)


def test_make_selector_refuses_unknown_names():
    with pytest.raises(ValueError, match="selector"):
        make_selector("greedy", STRATEGIES, 5, 2, 8, 12)


def test_level_arms_cap_the_agvs():
    """On two AGVs the sizes' AGV counts are capped and duplicate arms dropped."""
    arms = level_arms(("random",), 2)
    assert all(a.agvs <= 2 for a in arms) and len(arms) == len(set(arms))


def test_training_log_and_fit(tmp_path, ci):
    """The training tool refuses instances/test, reads the log it writes and fits a model from it."""
    held = tmp_path / "instances" / "test" / "t50"
    held.mkdir(parents=True)
    with pytest.raises(SystemExit, match="held out"):
        tuning_files([str(held)])
    log = tmp_path / "log.jsonl"
    rng = np.random.default_rng(0)
    with log.open("w") as out:
        for k in range(60):
            x = rng.random(len(FEATURE_NAMES))
            out.write(json.dumps({"features": x.tolist(), "reward": float(3 * x[0]), "file": f"f{k % 6}",
                                  "seed": 0}) + "\n")
        out.write(json.dumps({"done": True, "file": "f0", "seed": 0}) + "\n")
    x, y, groups, runs = read_log(log)
    assert x.shape == (60, len(FEATURE_NAMES)) and len(set(groups)) == 6
    model = fit_log(x, y, groups, alpha=0.01, runs=runs)
    assert model.meta["heldout_spearman"] > 0.7 and model.meta["heldout_within_run_spearman"] > 0.7
    out = tmp_path / "model.json"
    assert main(["--log", str(log), "--model", str(out)]) == 0
    assert load_model(out).meta["rows"] == 60
