#!/bin/sh
# The training log and the shipped model of solvers.guidance.Learned (repository root, venv active). Resumable:
# (file, seed) pairs already in the log are skipped.
S="instances/paper instances/medium instances/warehouse instances/large/large-wh100x100-t200a20-s300.json instances/large/large-wh100x100-t200a20-s301.json instances/large/large-wh100x100-t200a20-s302.json instances/large/large-wh100x100-t200a20-s303.json instances/large/large-wh100x100-t200a20-s304.json"
D=benchmarks/lns-guidance
uptime > $D/collect-load.txt
nice -n 10 python -m solvers.guidance_train --log $D/log.jsonl --time-limit 10 $S --seeds 100 101
nice -n 10 python -m solvers.guidance_train --log $D/log.jsonl --time-limit 2 $S --seeds 102
uptime >> $D/collect-load.txt
python -m solvers.guidance_train --log $D/log.jsonl --model solvers/models/lns_guidance.json
