"""Reinforcement learning: the IPPO dispatch environment, policy, trainer and the rl/hybrid solvers."""
