#!/usr/bin/env bash
# Regenerates instances/medium (run from the repository root): 50 tasks on a 40 x 60 warehouse grid,
# 5 AGVs (seeds 200-204) and 10 AGVs (seeds 210-214); 40 % storage work, releases over 600 s.
set -euo pipefail
COMMON="--map warehouse --rows 40 --cols 60 --tasks 50 --storage-fraction 0.4 --release-horizon 600 \
  --tightness 2,5 --zeta 1.2 --out-dir instances/medium"
hybrid-sched generate $COMMON --agvs 5 --seed 200 --count 5 --name medium-wh40x60-t50a5
hybrid-sched generate $COMMON --agvs 10 --seed 210 --count 5 --name medium-wh40x60-t50a10
