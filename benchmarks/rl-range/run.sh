#!/usr/bin/env bash
# The rl solver's range-masked rollouts (rl: every other sampled batch and a second greedy rollout decoded with the
# feasibility masks on instances with range limits) against rl-nomask (the model's configuration only), at 2 s,
# one cell at a time. Tuning first (instances/tuning/small-range, 24 range-limited instances; no optima: pairwise),
# then the held-out small test suite with its optima (rl.eval_suite: rl, rl_nomask, greedy, greedy_masked).
# Resumable (bench parts): a rerun skips recorded cells.
# Usage (from the root of the tree to measure): [OUT=DIR] bash benchmarks/rl-range/run.sh [PART ...]
#   PART in tuning test (default: tuning)
set -euo pipefail
OUT=${OUT:-benchmarks/rl-range}
parts=("$@"); [ ${#parts[@]} -eq 0 ] && parts=(tuning)
. "$(dirname "$0")/../heldout-lib.sh"  # log, bench, cmp
for p in "${parts[@]}"; do case $p in
  tuning)
    bench tuning instances/tuning/small-range --solvers rl,rl-nomask --time-limit 2 --jobs 1 ;;
  test)
    log "start test (rl.eval_suite)"
    python -m rl.eval_suite instances/test/small --time-limit 2 --out "$OUT/test-small.csv" > "$OUT/test-small.json"
    log "end test" ;;
esac; done
