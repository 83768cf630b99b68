#!/usr/bin/env bash
# The issue-10 must-show comparisons on the held-out test suites (instances/test/, seeds never tuned on).
# Each comparison is one bench invocation (all solvers of a comparison side by side, same seeds, --jobs 2);
# `uptime` is logged before and after every invocation. Resumable: a rerun skips recorded cells.
# Usage (repository root): bash benchmarks/heldout/run.sh [PART ...]   PART in small t50 t200 long ablation busy
set -euo pipefail
OUT=benchmarks/heldout
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(t50 t200 ablation busy small long)
log() { echo "$(date -u +%FT%TZ) $* | $(uptime)" >> "$OUT/load.log"; }
bench() { # name, then bench arguments
  local name=$1; shift
  log "start $name"
  hybrid-sched bench "$@" --out "$OUT/$name" --no-plots --no-progress || true
  log "end $name"
}
cmp() { # run dir, candidate, reference, out
  python -m hybrid_sched.bench.compare "$1" --candidate "$2" --reference "$3" --out "$4" || true
}
for p in "${parts[@]}"; do case $p in
  small)
    bench small-2s instances/test/small --solvers hybrid,rl,rule --time-limit 2 --jobs 2 --reference instances/test/small/optima.csv
    ;;
  t50)
    bench t50 instances/test/t50 --solvers hybrid,ls,routing,ga,rl --time-limit 1,10 --jobs 2 --reference instances/test/t50/reference.csv
    cmp $OUT/t50 hybrid instances/test/t50/reference.csv $OUT/t50/compare-hybrid.md
    ;;
  t200)
    bench t200 instances/test/t200 --solvers hybrid,ls,routing,ga,rl --time-limit 1,10 --jobs 2 --reference instances/test/t200/reference.csv
    cmp $OUT/t200 hybrid instances/test/t200/reference.csv $OUT/t200/compare-hybrid.md
    ;;
  ablation)
    bench ablation-t50 instances/test/t50 --solvers hybrid,hybrid-norouting,hybrid-nopolicy,hybrid-qp --time-limit 10 --jobs 2 --reference instances/test/t50/reference.csv
    cmp $OUT/ablation-t50 hybrid instances/test/t50/reference.csv $OUT/ablation-t50/compare-hybrid.md
    ;;
  busy)
    # hybrid at 2 s on the small test suite with two busy background processes on the 2 cores
    # (busy shell loops: this machine's /dev/null was once a regular file, and `yes > /dev/null` died on a full /dev)
    sh -c 'while :; do :; done' & y1=$!; sh -c 'while :; do :; done' & y2=$!
    bench small-2s-busy instances/test/small --solvers hybrid --time-limit 2 --jobs 1 --reference instances/test/small/optima.csv
    kill $y1 $y2 || true
    ;;
  long)
    # 60 s cells: the first four 200-task files and the four 1000-task files (8 instances x 5 solvers x 60 s = 20 min
    # at --jobs 2; all twelve would take 30 min of the session's last hour)
    bench long-60s $(ls instances/test/t200/*.json | head -4) instances/test/t1000 --solvers hybrid,ls,routing,ga,rl --time-limit 60 --jobs 2 --reference instances/test/t200/reference.csv --reference instances/test/t1000/reference.csv
    python -m hybrid_sched.bench.compare $OUT/long-60s --candidate hybrid --reference instances/test/t200/reference.csv --reference instances/test/t1000/reference.csv --out $OUT/long-60s/compare-hybrid.md || true
    ;;
esac; done
