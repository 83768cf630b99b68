#!/bin/sh
# All three selectors on the held-out test suites (reporting only; the default was chosen on tuning).
D=benchmarks/lns-guidance
uptime > $D/test-load.txt
nice -n 10 python $D/compare.py instances/test/t50 instances/test/t200 --allow-test --time-limit 1 --seeds 0 1 2 --out $D/test-1s.jsonl --summary $D/test-1s.md
uptime >> $D/test-load.txt
nice -n 10 python $D/compare.py instances/test/t50 instances/test/t200 --allow-test --time-limit 10 --seeds 0 1 --out $D/test-10s.jsonl --summary $D/test-10s.md
uptime >> $D/test-load.txt
