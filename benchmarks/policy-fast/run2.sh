#!/usr/bin/env bash
# hybrid (the policy's greedy start at <= 0.1 s per task) against hybrid-nopolicy on the tuning suites, and the
# 1000-task tuning files at 60 s. Usage (repository root): bash benchmarks/policy-fast/run2.sh NAME [PART ...]
set -euo pipefail
OUT=benchmarks/policy-fast/$1; shift
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(t200 t50 large1000)
mkdir -p "$OUT"
log() { echo "$(date -u +%FT%TZ) $* | $(uptime)" >> "$OUT/load.log"; }
for p in "${parts[@]}"; do
  log "start $p"
  case $p in
    t200|t50) hybrid-sched bench instances/tuning/$p --solvers hybrid,hybrid-nopolicy,ls --time-limit 1,10 --jobs 2 \
                --out "$OUT/$p" --no-plots --no-progress || true ;;
    large1000) mkdir -p "$OUT/large1000-in" && cp instances/large/large-wh100x100-t1000a50-s40*.json "$OUT/large1000-in/"
      hybrid-sched bench "$OUT/large1000-in" --solvers hybrid,hybrid-nopolicy --time-limit 60 --jobs 2 \
                --out "$OUT/$p" --no-plots --no-progress || true
      rm -rf "$OUT/large1000-in" ;;
  esac
  log "end $p"
  python -m hybrid_sched.bench.compare "$OUT/$p" --candidate hybrid --out "$OUT/$p/compare.md" || true
done
