"""The incumbent of an anytime search: the best plan so far under the one ranking rule."""

from __future__ import annotations

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import Evaluation, evaluate, is_better, plan_key

Routes = tuple[tuple[int, ...], ...]


def as_plan(routes) -> Routes:
    """``routes`` as a tuple of tuples of ints (hashable, comparable)."""
    return tuple(tuple(int(j) for j in r) for r in routes)


class Incumbent:
    """The best plan so far under :func:`hybrid_sched.evaluator.plan_key`, with its evaluation and source."""

    def __init__(self) -> None:
        self.ev: Evaluation | None = None
        self.routes: Routes | None = None
        self.source = ""

    def offer(self, ci: CompiledInstance, routes, source: str) -> bool:
        """Keep ``routes`` when they rank strictly better than the incumbent; whether they were kept."""
        routes = as_plan(routes)
        ev = evaluate(ci, routes)
        if self.ev is not None and not is_better(plan_key(ev), plan_key(self.ev)):
            return False
        self.ev, self.routes, self.source = ev, routes, source
        return True
