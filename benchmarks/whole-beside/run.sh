#!/usr/bin/env bash
# hybrid on instances CP-SAT solves whole: one local search with CP-SAT in a pause of it (or beside it), against
# the old order (hybrid-serial), the turn's timing (hybrid-fixedturn) and ls, at 2 s (README.md gives each part's
# tree). Tuning first (instances/tuning/small, instances/small), then the held-out test suite. One cell at a time
# (--jobs 1); busy parts run beside two busy shell loops on the two cores, load5 parts beside four. The bench gives a
# cell one worker unless --workers says otherwise; the -w2 parts give two (the default of `hybrid-sched solve`).
# Resumable: a rerun skips recorded cells.
# Usage (from the root of the tree to measure): [OUT=DIR] bash benchmarks/whole-beside/run.sh [PART ...]
#   PART in tuning tuning-busy tuning-load5 turn turn-load5 turn2-load5 turn2-busy turn3-load5 turn3-busy turn3
#   tuning-w2 tuning-w2-paused tuning-w2-busy test test-w2 test-busy test2 test2-busy test2-load5
#   final-w2
#   (default: tuning tuning-busy)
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
TEST="instances/test/small"
TEST_REF="--reference instances/test/small/optima.csv"
# run NAME LOAD SOLVERS SUITES_AND_REFS [more bench arguments]: one bench invocation at 2 s, one cell at a time;
# LOAD: quiet, busy (two busy shell loops on the two cores) or load5 (four: a load of about 5)
run() {
  local name=$1 load=$2 solvers=$3 suites=$4; shift 4
  case $load in busy) busy_on ;; load5) busy4_on ;; esac
  # shellcheck disable=SC2086  # the suites and their --reference arguments are word lists
  bench "$name" $suites --solvers "$solvers" --time-limit 2 --jobs 1 "$@"
  case $load in busy) busy_off ;; load5) busy4_off ;; esac
}
for p in "${parts[@]}"; do case $p in
  # the first version (0b8c87f, c73c889 for the -v0 folders, renamed after the run): hybrid against the old order
  tuning) run tuning quiet hybrid,hybrid-serial,ls "$TUNE $TUNE_REF" ;;
  tuning-busy) run tuning-busy busy hybrid,hybrid-serial,ls "$TUNE $TUNE_REF" ;;
  # issue 10: "69 % on average at a load of 5"
  tuning-load5) run tuning-load5 load5 hybrid,hybrid-serial,ls "$TUNE $TUNE_REF" ;;
  # after ac5ac73: CP-SAT's turn once the search has converged (hybrid) or after a fixed share (hybrid-fixedturn)
  turn) run turn quiet hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  turn-load5) run turn-load5 load5 hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  # after 5ee1fc7: no forced turn while the search has had less than half a core (a loaded machine)
  turn2-load5) run turn2-load5 load5 hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  turn2-busy) run turn2-busy busy hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  # after ead8e9e: the stall counted in the search's CPU seconds, not wall seconds
  turn3-load5) run turn3-load5 load5 hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  turn3-busy) run turn3-busy busy hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  turn3) run turn3 quiet hybrid,hybrid-fixedturn,ls "$TUNE $TUNE_REF" ;;
  tuning-w2) run tuning-w2 quiet hybrid,hybrid-serial,ls "$TUNE $TUNE_REF" --workers 2 ;;
  # after 3cdbf8e: hybrid pauses its search for CP-SAT at every worker count; hybrid-beside runs CP-SAT beside it
  tuning-w2-paused) run tuning-w2-paused quiet hybrid,hybrid-beside,ls "$TUNE $TUNE_REF" --workers 2 ;;
  tuning-w2-busy) run tuning-w2-busy busy hybrid,hybrid-serial,ls "$TUNE $TUNE_REF" --workers 2 ;;
  # the held-out suite, first version (e9b568a)
  test) run test quiet hybrid,hybrid-serial,ls,rl,rule "$TEST $TEST_REF" ;;
  test-w2) run test-w2 quiet hybrid,ls "$TEST $TEST_REF" --workers 2 ;;
  test-busy) run test-busy busy hybrid,ls "$TEST $TEST_REF" ;;
  # the final tree (CP-SAT's turn once the search has converged, in its CPU seconds)
  test2) run test2 quiet hybrid,ls "$TEST $TEST_REF" ;;
  test2-busy) run test2-busy busy hybrid,ls "$TEST $TEST_REF" ;;
  test2-load5) run test2-load5 load5 hybrid,ls "$TEST $TEST_REF" ;;
  # after the pause gives CP-SAT all the workers (before: one fewer, as beside): tuning, then test
  final-w2)
    run final-w2-tuning quiet hybrid,ls "$TUNE $TUNE_REF" --workers 2
    run final-w2-test quiet hybrid,ls "$TEST $TEST_REF" --workers 2 ;;
esac; done
