"""The local search's choice of perturbation: the random draw and Thompson sampling over PERTURB_ARMS."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.evaluator import evaluate
from hybrid_sched.generate import generate_instance, paper_config
from hybrid_sched.instance import parse_instance
from solvers.local_search import PERTURB_ARMS, LocalSearch, improve
from solvers.rule import dispatch_shortest_first

FAR = 1e12  # a deadline that never comes: the batch cap ends the search


@pytest.fixture(scope="module")
def ci():
    return compile_instance(parse_instance(generate_instance(paper_config(18, seed=3)), "<generated>"))


def test_thompson_perturbation_is_reproducible_and_never_worse(ci):
    """perturb="thompson" with the same seed and cap gives the same plan, no worse than its start, and tries arms."""
    start = dispatch_shortest_first(ci)
    stats: dict = {}
    a = improve(ci, start, FAR, np.random.default_rng(4), max_iters=400, perturb="thompson", stats=stats)
    b = improve(ci, start, FAR, np.random.default_rng(4), max_iters=400, perturb="thompson")
    assert a == b
    assert evaluate(ci, a).objective <= evaluate(ci, start).objective
    assert stats["perturbations"] > len(PERTURB_ARMS)


def test_random_is_the_default(ci):
    """Not naming perturb is the random draw."""
    start = dispatch_shortest_first(ci)
    a = improve(ci, start, FAR, np.random.default_rng(2), max_iters=300)
    b = improve(ci, start, FAR, np.random.default_rng(2), max_iters=300, perturb="random")
    assert a == b


def test_unknown_perturbation_is_refused(ci):
    with pytest.raises(ValueError, match="perturb"):
        LocalSearch(ci, dispatch_shortest_first(ci), FAR, np.random.default_rng(0), perturb="greedy")


def test_perturbation_reward(ci):
    """The reward is the per cent gained per thousand plans scored; fewer violations pay a whole objective."""
    ls = LocalSearch(ci, dispatch_shortest_first(ci), FAR, np.random.default_rng(0), perturb="thompson")
    ls.stats["evaluations"] = 3000
    ls.cur_key = (0, 99.0)
    assert ls._perturb_reward((0, 100.0), 1000) == pytest.approx(0.5)  # 1 % in 2,000 plans
    assert ls._perturb_reward((0, 98.0), 1000) == 0.0
    assert ls._perturb_reward((1, 50.0), 2000) == pytest.approx(100.0)
