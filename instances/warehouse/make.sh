#!/usr/bin/env bash
# Rebuild the MovingAI warehouse suite (see README.md). Run from the repository root.
set -euo pipefail
D=${MAPF_WAREHOUSE:-/work/shared/benchmarks/mapf_warehouse}
MAP=$D/warehouse-10-20-10-2-1.map
S=$D/scen-random/warehouse-10-20-10-2-1-random
OUT=instances/warehouse
conv() { hybrid-sched convert-movingai "$MAP" "$S-$1.scen" "${@:2}"; }
conv 1 --tasks 20  --agvs 4  --seed 1                    --name mai-wh-r1-t20a4-s1         --out $OUT/mai-wh-r1-t20a4-s1.json
conv 2 --tasks 20  --agvs 4  --seed 2                    --name mai-wh-r2-t20a4-s2         --out $OUT/mai-wh-r2-t20a4-s2.json
conv 3 --tasks 50  --agvs 8  --seed 3 --buckets 0,15     --name mai-wh-r3-b0-15-t50a8-s3   --out $OUT/mai-wh-r3-b0-15-t50a8-s3.json
conv 4 --tasks 50  --agvs 8  --seed 4 --buckets 25,44    --name mai-wh-r4-b25-44-t50a8-s4  --out $OUT/mai-wh-r4-b25-44-t50a8-s4.json
conv 5 --tasks 100 --agvs 10 --seed 5                    --name mai-wh-r5-t100a10-s5       --out $OUT/mai-wh-r5-t100a10-s5.json
conv 6 --tasks 100 --agvs 10 --seed 6                    --name mai-wh-r6-t100a10-s6       --out $OUT/mai-wh-r6-t100a10-s6.json
hybrid-sched validate $OUT/mai-wh-*.json
