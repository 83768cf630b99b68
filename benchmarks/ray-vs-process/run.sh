#!/usr/bin/env bash
# The must-show of issue 9 item 7: `--backend ray` and the process backend give the same cells and the
# same summary (up to timing columns) on instances/tiny and instances/small.
# Run from the repository root, with the project installed with the ray extra (pip install -e '.[ray]'):
#   bash benchmarks/ray-vs-process/run.sh
# Each suite is run by both backends into its own folder (the Ray run starts a local cluster of --jobs CPUs),
# then compare.py lists every difference apart from timing. Solvers whose results do not depend on the
# clock: rule and brute on tiny (T = 60 s: brute completes its enumeration on every tiny instance, which
# T = 10 s did not on the loaded machine); rule and ga --deterministic on small (ga stops at its
# generation cap of 1000, reached in 5-16 s; cpsat and ls stop on the clock on some small instances
# and then differ from run to run whichever backend runs them).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=benchmarks/ray-vs-process
py="${PYTHON:-python}"
{ date -u +%Y-%m-%dT%H:%M:%SZ; git rev-parse HEAD; uptime; nproc; } > "$out/run-info.txt"
for backend in process ray; do
  rm -rf "$out/tiny-$backend" "$out/small-$backend"
  $py -m hybrid_sched.cli bench instances/tiny --solvers rule,brute --time-limit 60 --jobs 2 \
      --reference instances/tiny/optima.csv --backend "$backend" --out "$out/tiny-$backend" --no-plots --no-progress
  $py -m hybrid_sched.cli bench instances/small --solvers rule,ga --deterministic --time-limit 120 --jobs 2 \
      --reference instances/small/optima.csv --backend "$backend" --out "$out/small-$backend" --no-plots --no-progress
  rm -f "$out/tiny-$backend/.lock" "$out/small-$backend/.lock"
  { echo "after $backend: $(date -u +%Y-%m-%dT%H:%M:%SZ) $(uptime)"; } >> "$out/run-info.txt"
done
$py "$out/compare.py" | tee "$out/comparison.txt"
