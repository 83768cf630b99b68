#!/usr/bin/env bash
# Issue 10's must-show on the held-out test suites (instances/test/, seeds never tuned or trained on), commits
# 3e2561d-aca9b61 (README.md gives each part's tree and the solver names then). Each
# comparison is one bench invocation (every solver side by side, same seeds); `uptime` is logged before and after.
# Resumable: a rerun skips recorded cells.
# Usage (from the root of the tree to measure): [OUT=DIR] bash benchmarks/heldout-final2/run.sh [PART ...]
#   PART in t50 t200 long200 long1000 ablation small busy (default: all, in that order)
set -euo pipefail
OUT=${OUT:-benchmarks/heldout-final2}
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(t50 t200 long200 long1000 ablation small busy)
. "$(dirname "$0")/../heldout-lib.sh"  # log, bench, cmp
T50=instances/test/t50/reference.csv; T200=instances/test/t200/reference.csv; T1000=instances/test/t1000/reference.csv
SMALL=instances/test/small/optima.csv
for p in "${parts[@]}"; do case $p in
  t50)
    bench t50 instances/test/t50 --solvers hybrid,ls,routing,ga,rl,hybrid-policy --time-limit 1,10 --jobs 2 \
      --reference $T50
    cmp $OUT/t50 --reference $T50 ;;
  t200)
    bench t200 instances/test/t200 --solvers hybrid,ls,routing,ga,rl,hybrid-policy --time-limit 1,10 --jobs 2 \
      --reference $T200
    cmp $OUT/t200 --reference $T200 ;;
  long200)
    # 0.3 s per task: hybrid-policy takes no policy start here, so it would be the same solver as hybrid
    bench t200-60s instances/test/t200 --solvers hybrid,ls,routing,ga,rl --time-limit 60 --jobs 2 --reference $T200
    cmp $OUT/t200-60s --reference $T200 ;;
  long1000)
    bench t1000-60s instances/test/t1000 --solvers hybrid,ls,routing,ga,rl,hybrid-policy --time-limit 60 --jobs 2 \
      --reference $T1000
    cmp $OUT/t1000-60s --reference $T1000 ;;
  ablation)
    bench ablation-t50 instances/test/t50 --solvers hybrid,hybrid-norouting,hybrid-insertfirst \
      --time-limit 10 --jobs 2 --reference $T50
    cmp $OUT/ablation-t50 --reference $T50 ;;
  small)
    # one cell at a time: "a quiet machine"
    bench small-2s instances/test/small --solvers hybrid,rl,rule --time-limit 2 --jobs 1 --reference $SMALL ;;
  busy)
    # two busy shell loops on the two cores
    sh -c 'while :; do :; done' & y1=$!; sh -c 'while :; do :; done' & y2=$!
    bench small-2s-busy instances/test/small --solvers hybrid --time-limit 2 --jobs 1 --reference $SMALL
    kill $y1 $y2 || true ;;
esac; done
