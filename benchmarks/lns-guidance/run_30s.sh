#!/bin/sh
# The three selectors at 30 s (where the hybrid runs LNS: limits >= LNS_MIN_LIMIT_S) on the 200-task tuning files.
S="instances/tuning/t200 instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
uptime > $D/tuning-30s-load.txt
nice -n 10 python $D/compare.py $S --time-limit 30 --seeds 0 --out $D/tuning-30s.jsonl --summary $D/tuning-30s.md
uptime >> $D/tuning-30s-load.txt
