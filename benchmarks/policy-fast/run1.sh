#!/usr/bin/env bash
# The policy stage re-costed on the fast decoder: hybrid against hybrid-policy (and ls) on the tuning suites.
# Usage (repository root): bash benchmarks/policy-fast/run1.sh NAME   (NAME: the output folder under this one)
set -euo pipefail
OUT=benchmarks/policy-fast/$1
mkdir -p "$OUT"
for s in t200 t50; do
  echo "$(date -u +%FT%TZ) start $s | $(uptime)" >> "$OUT/load.log"
  hybrid-sched bench instances/tuning/$s --solvers hybrid,hybrid-policy,ls --time-limit 1,10 --jobs 2 \
    --out "$OUT/$s" --no-plots --no-progress || true
  echo "$(date -u +%FT%TZ) end $s | $(uptime)" >> "$OUT/load.log"
  python -m hybrid_sched.bench.compare "$OUT/$s" --candidate hybrid-policy --out "$OUT/$s/compare.md" || true
done
