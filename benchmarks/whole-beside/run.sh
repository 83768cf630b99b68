#!/usr/bin/env bash
# Local search and CP-SAT at the same time on instances CP-SAT solves whole (hybrid) against one after the other
# (hybrid-serial) and against ls, at 2 s. Tuning first (instances/tuning/small, instances/small), then the held-out
# test suite. One cell at a time (--jobs 1); `busy` parts run beside two busy shell loops on the two cores.
# Resumable: a rerun skips recorded cells.
# Usage (from the root of the tree to measure): [OUT=DIR] bash benchmarks/whole-beside/run.sh [PART ...]
#   PART in tuning tuning-busy tuning-load5 turn turn-load5 turn2-load5 turn2-busy turn3-load5 turn3-busy turn3
#   tuning-w2 tuning-w2-paused tuning-w2-busy test test-w2 test-busy test2 test2-busy test2-load5
#   final-w2
#   (default: tuning tuning-busy)
# The bench gives each cell one worker unless --workers says otherwise, and with one worker hybrid runs its stages
# one after the other as before; the -w2 parts give it two (the default of `hybrid-sched solve`).
set -euo pipefail
OUT=${OUT:-benchmarks/whole-beside}
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(tuning tuning-busy)
. "$(dirname "$0")/../heldout-lib.sh"  # log, bench, cmp
busy_on() { sh -c 'while :; do :; done' & y1=$!; sh -c 'while :; do :; done' & y2=$!; }
busy_off() { kill $y1 $y2 || true; }
busy4_on() { busy_on; sh -c 'while :; do :; done' & y3=$!; sh -c 'while :; do :; done' & y4=$!; }
busy4_off() { busy_off; kill $y3 $y4 || true; }
TUNE="instances/tuning/small instances/small"
TUNE_REF="--reference instances/tuning/small/optima.csv --reference instances/small/optima.csv"
for p in "${parts[@]}"; do case $p in
  tuning)
    bench tuning $TUNE --solvers hybrid,hybrid-serial,ls --time-limit 2 --jobs 1 $TUNE_REF ;;
  tuning-busy)
    busy_on; bench tuning-busy $TUNE --solvers hybrid,hybrid-serial,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy_off ;;
  tuning-load5)
    # four busy shell loops: a load of about 5 on the two cores (issue 10: "69 % on average at a load of 5")
    busy4_on; bench tuning-load5 $TUNE --solvers hybrid,hybrid-serial,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy4_off ;;
  turn)
    # after ac5ac73: CP-SAT's turn once the search has converged (hybrid) or after a fixed share (hybrid-fixedturn)
    bench turn $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF ;;
  turn-load5)
    busy4_on; bench turn-load5 $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy4_off ;;
  turn2-load5)
    # after 5ee1fc7: no forced turn while the search has had less than half a core (a loaded machine)
    busy4_on; bench turn2-load5 $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy4_off ;;
  turn2-busy)
    busy_on; bench turn2-busy $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy_off ;;
  turn3-load5)
    # after ead8e9e: the stall counted in the search's CPU seconds, not wall seconds
    busy4_on; bench turn3-load5 $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy4_off ;;
  turn3-busy)
    busy_on; bench turn3-busy $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF
    busy_off ;;
  turn3)
    bench turn3 $TUNE --solvers hybrid,hybrid-fixedturn,ls --time-limit 2 --jobs 1 $TUNE_REF ;;
  tuning-w2)
    bench tuning-w2 $TUNE --solvers hybrid,hybrid-serial,ls --time-limit 2 --jobs 1 --workers 2 $TUNE_REF ;;
  tuning-w2-paused)
    # after 3cdbf8e: hybrid pauses its search for CP-SAT at every worker count; hybrid-beside runs CP-SAT beside it
    bench tuning-w2-paused $TUNE --solvers hybrid,hybrid-beside,ls --time-limit 2 --jobs 1 --workers 2 $TUNE_REF ;;
  tuning-w2-busy)
    busy_on; bench tuning-w2-busy $TUNE --solvers hybrid,hybrid-serial,ls --time-limit 2 --jobs 1 --workers 2 \
      $TUNE_REF
    busy_off ;;
  test)
    bench test instances/test/small --solvers hybrid,hybrid-serial,ls,rl,rule --time-limit 2 --jobs 1 \
      --reference instances/test/small/optima.csv ;;
  test2)
    # the final tree (CP-SAT's turn once the search has converged, in its CPU seconds)
    bench test2 instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 \
      --reference instances/test/small/optima.csv ;;
  test2-busy)
    busy_on; bench test2-busy instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 \
      --reference instances/test/small/optima.csv
    busy_off ;;
  test2-load5)
    busy4_on; bench test2-load5 instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 \
      --reference instances/test/small/optima.csv
    busy4_off ;;
  final-w2)
    # after the pause gives CP-SAT all the workers (before: one fewer, as beside): tuning, then test
    bench final-w2-tuning $TUNE --solvers hybrid,ls --time-limit 2 --jobs 1 --workers 2 $TUNE_REF
    bench final-w2-test instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 --workers 2 \
      --reference instances/test/small/optima.csv ;;
  test-w2)
    bench test-w2 instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 --workers 2 \
      --reference instances/test/small/optima.csv ;;
  test-busy)
    busy_on; bench test-busy instances/test/small --solvers hybrid,ls --time-limit 2 --jobs 1 \
      --reference instances/test/small/optima.csv
    busy_off ;;
esac; done
