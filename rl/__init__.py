"""Learning stack: the dispatch environment, the attention policy, the IPPO trainer and the ``rl`` solver.

Depends on ``hybrid_sched`` and ``solvers`` only; importing ``rl`` alone imports neither torch nor gymnasium.
"""
