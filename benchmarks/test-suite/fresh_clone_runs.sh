#!/usr/bin/env bash
# The README's two commands in a fresh clone with no ../shared, then the test command four more times.
cd /tmp/fresh/hs
{
echo "commit $(git rev-parse --short HEAD)  start $(date -u +%FT%TZ)  load $(cut -d' ' -f1-3 /proc/loadavg)"
s=$(date +%s)
python3 -m venv .venv && . .venv/bin/activate && pip install -q -e '.[test]' 2>&1 | grep -v "^WARNING: Location" 
echo "install: $(( $(date +%s) - s )) s"
ruff check . | tail -1
for i in 1 2 3 4 5; do
  s=$(date +%s); l0=$(cut -d' ' -f1 /proc/loadavg)
  python -m pytest -n 2 -p no:cacheprovider 2>&1 | tail -4 > /tmp/fresh/run$i.tail
  rc=${PIPESTATUS[0]}
  echo "run $i: rc=$rc  $(( $(date +%s) - s )) s  load at start $l0, end $(cut -d' ' -f1 /proc/loadavg)  | $(grep -E 'passed|failed' /tmp/fresh/run$i.tail | tail -1)"
done
# the demo command (first README command), in the same venv
s=$(date +%s); hybrid-sched solve instances/demo/demo-warehouse.json > /tmp/fresh/demo.json; echo "demo rc=$? $(( $(date +%s) - s )) s"
} > /tmp/fresh/log.txt 2>&1
