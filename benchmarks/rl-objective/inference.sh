#!/usr/bin/env bash
# Greedy decoding time (numpy actor, one BLAS thread) of the shipped model and the v1 model in one invocation,
# then the multi-start batch (20 starts x 8 augmentations), then numpy == torch greedy actions. From the repo root.
set -euo pipefail
OUT=benchmarks/rl-objective
{ date -u; uptime; } > $OUT/inference.load
nice -n 10 python -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json \
  instances/medium/medium-wh40x60-t50a5-s200.json --model rl/models/default --model rl/models/v1/default \
  --repeats 4 --no-torch > $OUT/inference-greedy.jsonl
nice -n 10 python -m rl.bench_infer instances/small/small-05-wh12x16-t12a4-return.json \
  instances/large/large-wh100x100-t200a20-s300.json --model rl/models/default --starts 20 --augments 8 \
  --repeats 2 --no-torch > $OUT/inference-multistart.jsonl
nice -n 10 python -m rl.bench_infer --check-actions instances/small instances/tuning/small instances/medium \
  --model rl/models/default > $OUT/check-actions.jsonl
{ date -u; uptime; } >> $OUT/inference.load
