#!/usr/bin/env bash
# The four 1000-task test files at 60 s (4 x 5 solvers x 60 s = 10 min at --jobs 2), as run.sh runs its parts.
# Usage (repository root): bash benchmarks/heldout-final/run-long1000.sh
set -euo pipefail
OUT=benchmarks/heldout-final
REF=instances/test/t1000/reference.csv
echo "$(date -u +%FT%TZ) start t1000-60s | $(uptime)" >> "$OUT/load.log"
hybrid-sched bench instances/test/t1000 --solvers hybrid,ls,routing,ga,rl --time-limit 60 --jobs 2 --reference $REF \
  --out $OUT/t1000-60s --no-plots --no-progress || true
echo "$(date -u +%FT%TZ) end t1000-60s | $(uptime)" >> "$OUT/load.log"
python -m hybrid_sched.bench.compare $OUT/t1000-60s --candidate hybrid --reference $REF \
  --out $OUT/t1000-60s/compare-hybrid.md || true
