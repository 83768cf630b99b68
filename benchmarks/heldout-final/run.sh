#!/usr/bin/env bash
# Issue 10's must-show comparisons on the held-out test suites (instances/test/, seeds never tuned or trained on),
# for the tree of this session's end. Each comparison is one bench invocation (every solver side by side, same seeds);
# `uptime` is logged before and after each invocation. Resumable: a rerun skips recorded cells.
# Usage (repository root): bash benchmarks/heldout-final/run.sh [PART ...]
#   PART in t50 t200 long small busy ablation (default: all, in that order)
set -euo pipefail
OUT=benchmarks/heldout-final
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(t50 t200 long small busy ablation)
. "$(dirname "$0")/../heldout-lib.sh"  # log, bench, cmp
T50=instances/test/t50/reference.csv; T200=instances/test/t200/reference.csv; SMALL=instances/test/small/optima.csv
for p in "${parts[@]}"; do case $p in
  t50)
    bench t50 instances/test/t50 --solvers hybrid,ls,routing,ga,rl --time-limit 1,10 --jobs 2 --reference $T50
    cmp $OUT/t50 --reference $T50 ;;
  t200)
    bench t200 instances/test/t200 --solvers hybrid,ls,routing,ga,rl --time-limit 1,10 --jobs 2 --reference $T200
    cmp $OUT/t200 --reference $T200 ;;
  long)
    # all eight 200-task files at 60 s (8 x 5 solvers x 60 s = 20 min at --jobs 2); the 1000-task files at 60 s
    # are benchmarks/heldout/long-60s (the code path above 100 tasks is unchanged since)
    bench t200-60s instances/test/t200 --solvers hybrid,ls,routing,ga,rl --time-limit 60 --jobs 2 --reference $T200
    cmp $OUT/t200-60s --reference $T200 ;;
  small)
    # one cell at a time: "a quiet machine"
    bench small-2s instances/test/small --solvers hybrid,rl,rule --time-limit 2 --jobs 1 --reference $SMALL ;;
  busy)
    # two busy shell loops on the two cores
    sh -c 'while :; do :; done' & y1=$!; sh -c 'while :; do :; done' & y2=$!
    bench small-2s-busy instances/test/small --solvers hybrid --time-limit 2 --jobs 1 --reference $SMALL
    kill $y1 $y2 || true ;;
  ablation)
    bench ablation-t50 instances/test/t50 --solvers hybrid,hybrid-norouting,hybrid-policy,hybrid-insertfirst \
      --time-limit 10 --jobs 2 --reference $T50
    cmp $OUT/ablation-t50 --reference $T50 ;;
esac; done
