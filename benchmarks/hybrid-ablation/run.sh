#!/usr/bin/env bash
# The ablation of the hybrid on tuning suites: one bench invocation per suite, every variant in it.
# Usage: bash benchmarks/hybrid-ablation/run.sh TREE OUT SUITE... (TREE: a copy of the packages to run, first on
# PYTHONPATH and the working directory, so that edits in the work tree during the run do not reach the cells)
set -euo pipefail
tree=$1; out=$2; shift 2
uptime | tee -a "$out.load.txt"
(cd "$tree" && PYTHONPATH="$tree" nice -n 10 hybrid-sched bench "$@" --out "$out" --no-progress --no-plots)
uptime | tee -a "$out.load.txt"
