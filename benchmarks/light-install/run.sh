#!/usr/bin/env bash
# Light install check (issue 9 item 6): `pip install -e .` without extras pulls no torch, and the demo,
# the default `hybrid`, `--solver rl`, `cpsat` and `mip` run in it; `train` says which extra to install.
# Usage: benchmarks/light-install/run.sh [VENV]   (default /tmp/venv-light; recreated; never inside the repo)
# Writes benchmarks/light-install/results.md.
set -uo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
VENV=${1:-/tmp/venv-light}
OUT=benchmarks/light-install/results.md
rm -rf "$VENV"
python3 -m venv "$VENV"
# shellcheck disable=SC1091
. "$VENV/bin/activate"
{
  echo "# Light install: pip install -e . (no extras)"
  echo
  echo "- date: $(date -u '+%Y-%m-%d %H:%M:%S UTC'); commit $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- pyproject.toml hybrid_sched solvers rl || echo ' (+ uncommitted work of the shared tree)')"
  echo "- load average before: $(cut -d' ' -f1-3 /proc/loadavg); python $(python -V 2>&1 | cut -d' ' -f2)"
  echo "- venv: $VENV (fresh)"
  echo
  echo '```'
  echo "\$ pip install -e $ROOT"
  start=$(date +%s)
  pip install -q -e "$ROOT" 2>&1 | grep -v "is ignored: it is neither a file nor a directory" | tail -3
  echo "(exit ${PIPESTATUS[0]}, $(( $(date +%s) - start )) s)"
  echo "\$ python -c 'import torch'"
  python -c 'import torch' 2>&1 | tail -1
  echo "\$ pip list | grep -i -E '^(torch|ray|cvxpy|ortools|highspy|numpy) '"
  pip list 2>/dev/null | grep -i -E '^(torch|ray|cvxpy|ortools|highspy|numpy) '
  for args in "" "--solver rl" "--solver cpsat" "--solver mip"; do
    echo "\$ hybrid-sched solve instances/demo/demo-warehouse.json $args --time-limit 10 > sol.json"
    /usr/bin/time -f "(wall %e s, peak RSS %M KB)" hybrid-sched solve instances/demo/demo-warehouse.json $args \
      --time-limit 10 > /tmp/light-install-sol.json 2> /tmp/light-install-err.txt
    rc=$?
    cat /tmp/light-install-err.txt
    echo "(exit $rc; status in the file: $(python -c 'import json; print(json.load(open("/tmp/light-install-sol.json"))["status"])' 2>&1))"
  done
  echo "\$ python -c 'import sys; from hybrid_sched.cli import main; main([\"solve\", \"instances/demo/demo-warehouse.json\", \"--time-limit\", \"10\", \"-o\", \"/tmp/light-install-sol.json\"]); print(sorted(m for m in sys.modules if m.split(\".\")[0] == \"torch\"))'"
  python -c 'import sys; from hybrid_sched.cli import main; main(["solve", "instances/demo/demo-warehouse.json", "--time-limit", "10", "-o", "/tmp/light-install-sol.json"]); print("torch modules imported:", sorted(m for m in sys.modules if m.split(".")[0] == "torch"))' 2>&1
  echo "\$ hybrid-sched train --config rl/configs/default.json --out /tmp/light-install-run"
  hybrid-sched train --config rl/configs/default.json --out /tmp/light-install-run 2>&1
  echo "(exit $?)"
  echo "\$ hybrid-sched solvers"
  hybrid-sched solvers 2>&1
  echo "(exit $?)"
  echo '```'
  echo
  echo "- load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
} > "$OUT" 2>&1
cat "$OUT"
