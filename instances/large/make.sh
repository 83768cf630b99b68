#!/usr/bin/env bash
# Regenerates instances/large (run from the repository root): 100 x 100 warehouse grids,
# 200 tasks x 20 AGVs (seeds 300-304, releases over 1200 s) and 1000 tasks x 50 AGVs
# (seeds 400-401, releases over 3600 s); 40 % storage work.
set -euo pipefail
COMMON="--map warehouse --rows 100 --cols 100 --storage-fraction 0.4 --tightness 2,5 --zeta 1.2 \
  --out-dir instances/large"
hybrid-sched generate $COMMON --tasks 200 --agvs 20 --release-horizon 1200 --seed 300 --count 5 \
  --name large-wh100x100-t200a20
hybrid-sched generate $COMMON --tasks 1000 --agvs 50 --release-horizon 3600 --seed 400 --count 2 \
  --name large-wh100x100-t1000a50
