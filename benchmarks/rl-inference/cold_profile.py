"""cProfile of the first greedy decode on fresh compiled instances (5 copies, after one warm-up on another copy).

    python benchmarks/rl-inference/cold_profile.py INSTANCE.json
"""

import cProfile
import pstats
import sys

from hybrid_sched.instance import load_instance
from rl.decode import decode
from rl.np_policy import load_policy
from rl.solver import DEFAULT_CHECKPOINT

agent, cfg = load_policy(DEFAULT_CHECKPOINT)
decode(agent, [load_instance(sys.argv[1])], cfg)
fresh = [load_instance(sys.argv[1]) for _ in range(5)]
prof = cProfile.Profile()
prof.enable()
for ci in fresh:
    decode(agent, [ci], cfg)
prof.disable()
pstats.Stats(prof).sort_stats("cumulative").print_stats(14)
