#!/usr/bin/env bash
# The rl solver with candidate policies against the shipped model, on a suite with proven optima.
#   OUT=benchmarks/rl-teacher-data PYTHONPATH=FROZEN_TREE bash benchmarks/rl-teacher-data/run.sh NAME SUITE MODEL...
# One rl.eval_suite invocation (the models in turn on each instance, 2 s each, so they share the load), the
# load average before and after, the per-instance CSV and the JSON summaries.
set -euo pipefail
name=$1 suite=$2
shift 2
models=()
for m in "$@"; do models+=(--model "$m"); done
out=${OUT:-benchmarks/rl-teacher-data}
uptime > "$out/$name-load.txt"
git -C "${PYTHONPATH:-.}" rev-parse --short HEAD >> "$out/$name-load.txt"
python -m rl.eval_suite "$suite" "${models[@]}" --time-limit 2 --no-rangemask --out "$out/$name.csv" > "$out/$name.json"
uptime >> "$out/$name-load.txt"
