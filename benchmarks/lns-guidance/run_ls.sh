#!/bin/sh
# The local-search perturbation comparisons of benchmarks/lns-guidance/README.md (repository root, venv active).
S="instances/paper instances/medium instances/warehouse instances/tuning/t50 instances/tuning/t200 instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
for T in ${1:-1 10}; do
  SEEDS="0 1 2"; [ "$T" = 10 ] && SEEDS="0"
  uptime > $D/ls-${T}s-load.txt
  nice -n 10 python $D/compare_ls.py $S --time-limit $T --seeds $SEEDS --out $D/ls-${T}s.jsonl --summary $D/ls-${T}s.md
  uptime >> $D/ls-${T}s-load.txt
done
