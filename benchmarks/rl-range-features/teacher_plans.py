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
from rl.train import read_teacher_plans, teacher_plans

config, run_dir, worker, workers = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
args = args_from_dict(json.loads(Path(config).read_text()), config)
pool = sample_pool(args.seed, args.pool_size, SamplerSpec((args.task_min, args.task_max), (args.agv_min, args.agv_max),
                                                          args.sampler, args.range_share))
run_dir.mkdir(parents=True, exist_ok=True)
have = read_teacher_plans(run_dir / "teacher.jsonl", pool, args)
teacher_plans(pool, args, run_dir, indices=[i for i in range(len(pool)) if i % workers == worker and i not in have],
              name=f"teacher-{worker}.jsonl")  # resumes its own file
