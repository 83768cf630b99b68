"""One status decision: :func:`build_solution` labels a plan, solvers state only their proofs.

``NO_PROOF`` becomes ``feasible`` or ``unknown`` by the evaluator's verdict; a
claim the evaluator contradicts is a :class:`SolverBugError`; an ``optimal``
claim carries a bound within ``OPTIMALITY_GAP`` of its objective, and the file
``solution_to_dict`` writes for it passes ``check_solution``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hybrid_sched.errors import SolverBugError
from hybrid_sched.instance import load_instance
from hybrid_sched.solution import (
    NO_PROOF,
    OPTIMALITY_GAP,
    build_solution,
    check_solution,
    solution_to_dict,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "spec_examples"


def _all_on_first_agv(ci) -> list[list[int]]:
    return [list(range(ci.num_tasks))] + [[] for _ in range(ci.num_agvs - 1)]


def _spread(ci) -> list[list[int]]:
    routes: list[list[int]] = [[] for _ in range(ci.num_agvs)]
    for j in range(ci.num_tasks):
        routes[j % ci.num_agvs].append(j)
    return routes


def test_no_proof_is_decided_by_the_evaluator():
    """NO_PROOF: feasible for a valid plan, unknown for one that breaks hard balance, unknown without a plan."""
    ci = load_instance(EXAMPLES / "ex-012-hard-balance.json")
    broken = build_solution(ci, "test", _all_on_first_agv(ci), NO_PROOF)
    assert broken.evaluation.violations and broken.status == "unknown" and broken.exit_code == 4
    valid = build_solution(ci, "test", _spread(ci), NO_PROOF)
    assert valid.evaluation.is_valid and valid.status == "feasible" and valid.exit_code == 0
    assert build_solution(ci, "test", None, NO_PROOF).status == "unknown"


def test_claims_the_evaluator_contradicts_are_solver_bugs():
    """'feasible' or 'optimal' with a broken hard constraint, 'infeasible' with a valid plan: SolverBugError."""
    ci = load_instance(EXAMPLES / "ex-012-hard-balance.json")
    for claim in ("feasible", "optimal"):
        with pytest.raises(SolverBugError, match="balance"):
            build_solution(ci, "test", _all_on_first_agv(ci), claim)
    with pytest.raises(SolverBugError, match="infeasible"):
        build_solution(ci, "test", _spread(ci), "infeasible")


def test_an_optimal_claim_carries_a_bound_within_the_gap():
    """optimal: bound None becomes the objective; a bound inside the gap is kept; one outside is refused."""
    ci = load_instance(EXAMPLES / "ex-001-grid.json")
    routes = _spread(ci)
    plain = build_solution(ci, "test", routes, "optimal")
    objective = plain.objective
    assert plain.bound == objective
    close = objective - 0.5 * OPTIMALITY_GAP * max(1.0, abs(objective))
    assert build_solution(ci, "test", routes, "optimal", bound=close).bound == close
    with pytest.raises(SolverBugError, match="gap"):
        build_solution(ci, "test", routes, "optimal", bound=objective - 3 * OPTIMALITY_GAP * max(1.0, objective))
    # a proven bound further away is an honest 'feasible'
    assert build_solution(ci, "test", routes, NO_PROOF, bound=objective * 0.9).status == "feasible"


def test_written_optimal_claims_pass_evaluate_and_tampered_ones_do_not():
    """solution_to_dict of an optimal claim is consistent; the same file with bound null or 1 % low is not."""
    ci = load_instance(EXAMPLES / "ex-001-grid.json")
    sol = build_solution(ci, "test", _spread(ci), "optimal")
    doc = json.loads(json.dumps(solution_to_dict(ci, sol, paths=False)))
    assert check_solution(ci, doc).problems == ()
    for bound, why in ((None, "bound: missing (null)"), (doc["objective"] * 0.99, "differs from the objective")):
        problems = check_solution(ci, dict(doc, bound=bound)).problems
        assert len(problems) == 1 and problems[0].startswith("bound: ") and why in problems[0]
    assert check_solution(ci, dict(doc, status="feasible", bound=doc["objective"] * 0.99)).problems == ()
