"""The collision-aware mode of the dispatch environment (rl.collision, EnvConfig.collisions).

The structured reward's collision term is -500 per conflict a step adds to the naive timed paths
(shortest paths on the earliest timetable, ignoring the others): on a crossing the two first tasks
collide at the centre and the step that makes the conflict pays for it; with the switch off the
reward is the plain structured one.
"""

from __future__ import annotations

import pytest

from hybrid_sched.compiled import compile_instance
from hybrid_sched.instance import parse_instance
from hybrid_sched.timed import find_conflicts
from rl.collision import COLLISION_REWARD, CollisionTracker
from rl.env import DispatchEnv, EnvConfig


def _cross() -> dict:
    pos = {"C": (0, 0), "N": (0, 1), "S": (0, -1), "E": (1, 0), "W": (-1, 0)}
    return {
        "format": "hybrid-sched/instance@1",
        "name": "cross",
        "map": {"nodes": [{"id": k, "x": float(x), "y": float(y)} for k, (x, y) in pos.items()],
                "edges": [{"from": "C", "to": k} for k in "NSEW"]},
        "agvs": [{"id": "a", "start": "W"}, {"id": "b", "start": "N"}],
        "tasks": [{"id": "east", "pickup": "E", "delivery": "E"}, {"id": "south", "pickup": "S", "delivery": "S"}],
        "constraints": {"conflicts": "avoid"},
    }


def test_tracker_counts_the_naive_conflicts():
    """Both AGVs cross C at t = 1 on their earliest timetable: one node conflict, the tracker's count."""
    ci = compile_instance(parse_instance(_cross()))
    tr = CollisionTracker(ci)
    assert tr.add(0, 0, pickup_end=2.0, completion=2.0) == 0
    assert tr.add(1, 1, pickup_end=2.0, completion=2.0) == 1
    assert tr.conflicts == len(find_conflicts(ci, tr.paths)) == 1
    assert [s.node for s in tr.paths[1]] == ["N", "C", "S"]
    assert tr.congestion().shape == (2, 2)


@pytest.mark.parametrize("collisions", [False, True])
def test_structured_reward_pays_for_the_collision(collisions):
    """With the switch on, the step that makes the conflict pays -500 (in reward_scale units) more."""
    ci = compile_instance(parse_instance(_cross()))
    rewards = {}
    for on in (False, collisions):
        env = DispatchEnv([ci], config=EnvConfig(reward_mode="structured", reward_scale=1.0, collisions=on))
        env.reset(seed=0)
        total = []
        for _ in range(2):
            a = env.decider
            _, r, _, _, info = env.step(0 if a == 0 else 1)
            total.append(r)
            assert ("congestion" in info) == on
        rewards[on] = total
    diff = [x - y for x, y in zip(rewards[collisions], rewards[False])]
    assert sum(diff) == pytest.approx(COLLISION_REWARD if collisions else 0.0)
