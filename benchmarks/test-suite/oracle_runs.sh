#!/usr/bin/env bash
# Old oracle (5d8fc1b, random hypothesis draws) vs new (tests/hybrid_sched/test_evaluator.py, fresh random
# draws through HYPOTHESIS_PROFILE=explore, then the default derandomised profile), 3 runs each.
# Usage: bash benchmarks/test-suite/oracle_runs.sh (repository root, venv active)
set -u
root=$(pwd); old=$(mktemp -d); git show 5d8fc1b:tests/hybrid_sched/test_evaluator.py > "$old/test_old_evaluator.py"
date -u +%FT%TZ; uptime; git log --oneline -1
for i in 1 2 3; do
  echo "old oracle, random run $i:"; (cd "$old" && nice -n 5 python -m pytest -q -p no:cacheprovider -k oracle test_old_evaluator.py 2>&1 | grep -E "ZeroDivisionError: |passed|failed" | sort | uniq -c | head -3)
done
for i in 1 2 3; do
  echo "new oracle, explore (random) run $i:"; HYPOTHESIS_PROFILE=explore nice -n 5 python -m pytest -q -p no:cacheprovider tests/hybrid_sched/test_evaluator.py 2>&1 | tail -1
done
for i in 1 2; do
  echo "new oracle, default (derandomised) run $i:"; nice -n 5 python -m pytest -q -p no:cacheprovider tests/hybrid_sched/test_evaluator.py 2>&1 | tail -1
done
date -u +%FT%TZ; uptime
