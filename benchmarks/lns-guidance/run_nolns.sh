#!/bin/sh
# LNS turns by solvers.lns.search (round robin) against no LNS (the hybrid under LNS_MIN_LIMIT_S), 10 s, on
# 50-200-task tuning files (repository root, venv active).
S="instances/tuning/t50 instances/tuning/t200 instances/medium instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
uptime > $D/nolns-10s-load.txt
nice -n 10 python $D/compare.py $S --selectors portfolio-nolns round-robin --time-limit 10 --seeds 0 --out $D/nolns-10s.jsonl --summary $D/nolns-10s.md
uptime >> $D/nolns-10s-load.txt
