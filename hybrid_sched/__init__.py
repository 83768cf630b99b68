"""hybrid-sched: AGV fleet scheduling with exact solvers, baselines and a learned (IPPO) hybrid planner.

The domain layer: instance files, the compiled instance, the one evaluator,
solutions, generators and the CLI. Solvers live in the ``solvers`` package and
the learning code in ``rl``.
"""

from hybrid_sched.compiled import CompiledInstance, compile_instance
from hybrid_sched.evaluator import Evaluation, evaluate
from hybrid_sched.instance import Instance, load_instance, parse_instance, read_instance

__all__ = [
    "CompiledInstance",
    "Evaluation",
    "Instance",
    "compile_instance",
    "evaluate",
    "load_instance",
    "parse_instance",
    "read_instance",
]
__version__ = "0.1.0"
