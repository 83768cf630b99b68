"""Fixtures of the hybrid_sched tests."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

CRAFTED_CONFLICT = {
    "format": "hybrid-sched/instance@1",
    "name": "crafted-conflict",
    "map": {"grid": ["....."] * 5},
    "agvs": [{"id": "agv0", "start": "r2c0"}, {"id": "agv1", "start": "r0c2"},
             {"id": "agv2", "start": "r0c0"}, {"id": "agv3", "start": "r0c1"}],
    "tasks": [{"id": "t0", "pickup": "r2c1", "delivery": "r2c4", "pickup_service": 1, "delivery_service": 1,
               "due": 20},
              {"id": "t1", "pickup": "r1c2", "delivery": "r4c2", "pickup_service": 1, "delivery_service": 1,
               "due": 4}],
    "constraints": {"conflicts": "avoid", "clearance": 1},
}
"""A 5 x 5 open grid where agv0 (t0, along row 2) and agv1 (t1, down column 2) both pass r2c2 at time 3
(a node conflict) and agv2/agv3 swap r0c0 and r0c1 over (0, 1) (a head-on conflict); t1 is due at 4 and
completes at 6 (late by 2), t0 is on time."""


@dataclass(frozen=True)
class Crafted:
    """A crafted solution file and its instance file."""

    instance_path: Path
    solution_path: Path
    ci: Any
    doc: dict


@pytest.fixture
def crafted_conflict(tmp_path) -> Crafted:
    """The solution of :data:`CRAFTED_CONFLICT` with its two conflicts, written by build_solution (status
    ``unknown``, both conflicts among its violations), as files in ``tmp_path``."""
    from hybrid_sched.compiled import compile_instance
    from hybrid_sched.instance import parse_instance
    from hybrid_sched.solution import build_solution, solution_to_dict
    from hybrid_sched.timed import Execution, Stay, TaskTimes

    ci = compile_instance(parse_instance(CRAFTED_CONFLICT))
    paths = [[Stay("r2c0", 0, 0), Stay("r2c1", 1, 2), Stay("r2c2", 3, 3), Stay("r2c3", 4, 4), Stay("r2c4", 5, None)],
             [Stay("r0c2", 0, 0), Stay("r1c2", 1, 2), Stay("r2c2", 3, 3), Stay("r3c2", 4, 4), Stay("r4c2", 5, None)],
             [Stay("r0c0", 0, 0), Stay("r0c1", 1, None)],
             [Stay("r0c1", 0, 0), Stay("r0c0", 1, None)]]
    execution = Execution(paths, {0: TaskTimes(1, 2, 5, 6), 1: TaskTimes(1, 2, 5, 6)})
    sol = build_solution(ci, "crafted", [[0], [1], [], []], None, execution=execution)
    doc = json.loads(json.dumps(solution_to_dict(ci, sol)))
    inst_path, sol_path = tmp_path / "crafted-conflict.json", tmp_path / "crafted-conflict.solution.json"
    inst_path.write_text(json.dumps(CRAFTED_CONFLICT))
    sol_path.write_text(json.dumps(doc))
    return Crafted(inst_path, sol_path, ci, doc)
