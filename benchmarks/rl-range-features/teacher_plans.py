"""Compute a training run's teacher plans in several processes before the run (the run then reads them).

``python benchmarks/rl-range-features/teacher_plans.py CONFIG.json RUN_DIR WORKER WORKERS``: worker ``WORKER`` of
``WORKERS`` solves the pool instances ``i`` with ``i % WORKERS == WORKER`` into ``RUN_DIR/teacher-WORKER.jsonl``;
``cat RUN_DIR/teacher-*.jsonl >> RUN_DIR/teacher.jsonl`` then ``hybrid-sched train --config CONFIG.json --out RUN_DIR``.
The pool is the one ``rl.train.train`` draws from the config (same seed, size and sampler). Plans already in
``RUN_DIR/teacher.jsonl`` or in the worker's own file (same teacher, time and instance: a smaller pool's plans,
whose instances are this pool's first ones) are not solved again."""

import json
import sys
from pathlib import Path

from rl.config import args_from_dict
from rl.sampling import SamplerSpec, sample_pool
from rl.train import read_teacher_plans
from solvers import Budget, get_solver

config, run_dir, worker, workers = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
args = args_from_dict(json.loads(Path(config).read_text()), config)
pool = sample_pool(args.seed, args.pool_size, SamplerSpec((args.task_min, args.task_max), (args.agv_min, args.agv_max),
                                                          args.sampler, args.range_share))
run_dir.mkdir(parents=True, exist_ok=True)
solver = get_solver(args.bc_teacher)
have = {**read_teacher_plans(run_dir / "teacher.jsonl", pool, args),  # a rerun resumes its own file too
        **read_teacher_plans(run_dir / f"teacher-{worker}.jsonl", pool, args)}
with open(run_dir / f"teacher-{worker}.jsonl", "a", encoding="utf-8") as fh:
    for i, ci in enumerate(pool):
        if i % workers != worker or i in have:
            continue
        sol = solver.solve(ci, Budget(time_limit_s=args.bc_teacher_time, workers=1), seed=args.seed + i)
        routes = [[int(j) for j in r] for r in sol.routes]
        fh.write(json.dumps({"index": i, "instance": ci.instance.name, "teacher": args.bc_teacher,
                             "time_s": args.bc_teacher_time, "objective": sol.objective, "routes": routes}) + "\n")
        fh.flush()
