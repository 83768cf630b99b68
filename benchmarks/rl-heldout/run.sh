#!/usr/bin/env bash
# The rl solver (default samples, T = 2), greedy, the multi-start batch and the rule against the proven optima:
# the held-out test suite, then the tuning suites for comparison. The shipped model and the previous (v1) one
# run in the same invocation, instance by instance in turn. Run from the repository root.
set -euo pipefail
OUT=benchmarks/rl-heldout
for suite in test/small tuning/small small; do
  tag=${suite//\//-}
  { date -u; uptime; } > "$OUT/$tag.load"
  nice -n 10 python -m rl.eval_suite "instances/$suite" --model rl/models/default --model rl/models/v1/default \
    --time-limit 2 --out "$OUT/$tag.csv" > "$OUT/$tag.json"
  { date -u; uptime; } >> "$OUT/$tag.load"
done
