"""The hybrid before and after its split (rl/hybrid.py -> solvers/portfolio.py, solvers/lns.py): same results?

``python benchmarks/hybrid-split/compare.py SOLVER_TREE T FILE...`` imports
``rl.hybrid`` from ``SOLVER_TREE`` (a checkout of ``rl``, ``solvers`` and
``hybrid_sched``: put it first on ``PYTHONPATH``), solves each instance file
with each of the six hybrid variants for ``T`` seconds (in process, seed 0,
one at a time) and prints one JSON line per cell: the tree, the variant, the
instance, status, objective, bound, the stage that found the plan and the
wall time. Run it once on the tree before the split and once on the tree
after; ``run.sh`` does both and ``summary.py`` compares them.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    tree, limit, files = argv[0], float(argv[1]), argv[2:]
    import rl.hybrid as hybrid
    from hybrid_sched.instance import load_instance
    from solvers.base import Budget

    assert Path(hybrid.__file__).resolve().is_relative_to(Path(tree).resolve()), hybrid.__file__
    variants = [hybrid.HybridSolver, hybrid.HybridRlSolver, hybrid.HybridRlQpSolver, hybrid.HybridRlMipSolver,
                hybrid.HybridNoLsSolver, hybrid.HybridNoMipSolver]
    for path in files:
        ci = load_instance(path)
        for cls in variants:
            solver = cls()
            t0 = time.monotonic()
            sol = solver.solve(ci, Budget(time_limit_s=limit), seed=0)
            print(json.dumps({"tree": tree, "solver": solver.name, "instance": Path(path).stem,
                              "status": sol.status, "objective": sol.objective, "bound": sol.bound,
                              "best_source": sol.stats.get("best_source"),
                              "wall_s": round(time.monotonic() - t0, 3)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
