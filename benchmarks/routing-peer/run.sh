#!/usr/bin/env bash
# Old (pickup/delivery pair model, fc96c80) and new routing, with rule and ls, same invocation, one cell at a time.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=benchmarks/routing-peer
FILES="instances/medium/*.json instances/large/large-wh100x100-t200a20-*.json"
for T in 1 10; do
  uptime | tee -a $OUT/load.txt
  nice -n 10 python $OUT/compare.py $OUT/results.jsonl $T old,new,rule,ls $FILES > /dev/null
done
uptime | tee -a $OUT/load.txt
