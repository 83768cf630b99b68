#!/usr/bin/env bash
# Range-masked rollouts in the rl solver (every other sampled batch and a second greedy rollout decoded with the
# feasibility masks on instances with range limits) against the model's own configuration only, at 2 s, one cell at
# a time. The tuning run was made at 0b8c87f, where `rl` had the masks and `rl-nomask` did not; since then the masks
# are off by default (`rl`) and on in `rl-rangemask`, the names the `tuning` part now uses (a rerun would add cells).
# Tuning: instances/tuning/small-range, 24 range-limited instances, no optima: pairwise. Test: the held-out small
# suite with its optima (rl.eval_suite: rl, rl_rangemask, greedy, greedy_masked, multi_start, rule).
# Resumable (bench parts): a rerun skips recorded cells.
# Usage (from the root of the tree to measure): [OUT=DIR] bash benchmarks/rl-range/run.sh [PART ...]
#   PART in tuning test (default: tuning)
set -euo pipefail
OUT=${OUT:-benchmarks/rl-range}
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(tuning)
. "$(dirname "$0")/../heldout-lib.sh"  # log, bench, cmp
for p in "${parts[@]}"; do case $p in
  tuning)
    bench tuning instances/tuning/small-range --solvers rl-rangemask,rl --time-limit 2 --jobs 1 ;;
  test)
    log "start test (rl.eval_suite)"
    python -m rl.eval_suite instances/test/small --time-limit 2 --out "$OUT/test-small.csv" > "$OUT/test-small.json"
    log "end test" ;;
esac; done
