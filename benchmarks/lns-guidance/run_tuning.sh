#!/bin/sh
# The tuning comparisons of benchmarks/lns-guidance/README.md (from the repository root, venv active).
S="instances/paper instances/medium instances/warehouse instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
uptime > $D/tuning-load.txt
nice -n 10 python $D/compare.py $S --time-limit 1 --seeds 0 1 2 --out $D/tuning-1s.jsonl --summary $D/tuning-1s.md
uptime >> $D/tuning-load.txt
nice -n 10 python $D/compare.py $S --time-limit 10 --seeds 0 1 --out $D/tuning-10s.jsonl --summary $D/tuning-10s.md
uptime >> $D/tuning-load.txt
