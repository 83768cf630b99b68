"""CP-SAT's warm start (``hint_routes``): never worse than a valid hint, used when there is no time to search.

- With the brute-force optimum as the hint, the result is never worse than it,
  for both models (route enumeration and circuit alone), and at a budget too
  small to build a model the hint itself (not the rule) is returned.
- A hint worse than the rule does not make the result worse than the rule.
- A hint of the wrong shape is refused, naming the argument.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hybrid_sched.evaluator import evaluate
from hybrid_sched.instance import load_instance
from solvers.base import Budget
from solvers.brute import BruteForceSolver
from solvers.cpsat import CpSatSolver
from solvers.rule import dispatch_shortest_first

TINY = sorted((Path(__file__).resolve().parents[2] / "instances" / "tiny").glob("tiny-0[2-6]-*.json"))


def _leq(a: float, b: float) -> bool:
    return a <= b + 1e-9 * max(1.0, abs(b))


@pytest.mark.parametrize("path", TINY, ids=lambda p: p.stem)
@pytest.mark.parametrize("routes", [True, False], ids=["routes", "circuit"])
def test_optimal_hint_is_never_worsened(path: Path, routes: bool) -> None:
    ci = load_instance(path)
    brute = BruteForceSolver().solve(ci, Budget(time_limit_s=30.0), seed=0)
    # every TINY instance used here has a valid optimum (the suite's infeasible ones are not in TINY)
    assert brute.status == "optimal" and brute.routes is not None and brute.evaluation.is_valid
    hint = brute.routes
    sol = CpSatSolver(routes=routes).solve(ci, Budget(time_limit_s=5.0), seed=0, hint_routes=hint)
    assert sol.routes is not None and sol.evaluation.is_valid
    assert _leq(sol.objective, brute.objective), (sol.objective, brute.objective)
    assert sol.stats["hint_objective"] == pytest.approx(evaluate(ci, hint).objective)


def test_hint_is_returned_without_time_to_search() -> None:
    """No time to build a model: the result is the hint, which is better than the rule here."""
    for path in TINY:
        ci = load_instance(path)
        brute = BruteForceSolver().solve(ci, Budget(time_limit_s=30.0), seed=0)
        rule = evaluate(ci, dispatch_shortest_first(ci))
        if brute.evaluation.is_valid and rule.is_valid and brute.objective < rule.objective - 1e-6:
            break
    else:
        raise AssertionError("no tiny instance where the optimum beats the rule: the test lost its case")
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=0.0), seed=0, hint_routes=brute.routes)
    assert sol.stats["schedule_from"] == "hint"
    assert sol.objective == pytest.approx(brute.objective)


def test_bad_hint_keeps_the_rule_and_wrong_shape_is_refused() -> None:
    ci = load_instance(TINY[-1])
    rule = evaluate(ci, dispatch_shortest_first(ci))
    # everything on the first AGV: valid or not, never better than what the solver returns
    worst = (tuple(range(ci.num_tasks)),) + ((),) * (ci.num_agvs - 1)
    sol = CpSatSolver().solve(ci, Budget(time_limit_s=0.0), seed=0, hint_routes=worst)
    if rule.is_valid:
        assert _leq(sol.objective, rule.objective)
    with pytest.raises(ValueError, match="hint_routes"):
        CpSatSolver().solve(ci, Budget(time_limit_s=1.0), seed=0, hint_routes=((),) * (ci.num_agvs + 1))
