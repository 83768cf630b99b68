#!/bin/sh
# solvers.lns.search with the round robin (a last local-search turn when no neighbourhood is left) against the
# portfolio's own LNS loop, on the tuning files of run_tuning.sh (repository root, venv active).
S="instances/paper instances/medium instances/warehouse instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
[ "$1" = 10 ] || { uptime > $D/loop-1s-load.txt
nice -n 10 python $D/compare.py $S --selectors portfolio round-robin --time-limit 1 --seeds 0 1 2 --out $D/loop-1s.jsonl --summary $D/loop-1s.md
uptime >> $D/loop-1s-load.txt; }
uptime > $D/loop-10s-load.txt
nice -n 10 python $D/compare.py $S --selectors portfolio round-robin --time-limit 10 --seeds 0 --out $D/loop-10s.jsonl --summary $D/loop-10s.md
uptime >> $D/loop-10s-load.txt
