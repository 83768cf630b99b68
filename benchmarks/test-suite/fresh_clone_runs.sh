#!/usr/bin/env bash
# The README's two commands in a fresh clone with no ../shared, then the test command four more times.
# usage: git clone REPO DIR (in a folder with nothing else: no shared/), then bash fresh_clone_runs.sh DIR
cd "${1:?a fresh clone}" || exit 2
OUT=$(mktemp -d)
{
echo "commit $(git rev-parse --short HEAD)  start $(date -u +%FT%TZ)  load $(cut -d' ' -f1-3 /proc/loadavg)"
s=$(date +%s)
python3 -m venv .venv && . .venv/bin/activate && pip install -q -e '.[test]' 2>&1 | grep -v "^WARNING: Location" 
echo "install: $(( $(date +%s) - s )) s"
ruff check . | tail -1
for i in 1 2 3 4 5; do
  s=$(date +%s); l0=$(cut -d' ' -f1 /proc/loadavg)
  python -m pytest -n 2 -p no:cacheprovider 2>&1 | tail -4 > "$OUT/run$i.tail"
  rc=${PIPESTATUS[0]}
  echo "run $i: rc=$rc  $(( $(date +%s) - s )) s  load at start $l0, end $(cut -d' ' -f1 /proc/loadavg)  | $(grep -E 'passed|failed' "$OUT/run$i.tail" | tail -1)"
done
# the demo command (first README command), in the same venv
s=$(date +%s); hybrid-sched solve instances/demo/demo-warehouse.json > "$OUT/demo.json"; echo "demo rc=$? $(( $(date +%s) - s )) s"
} 2>&1 | tee "$OUT/log.txt"
