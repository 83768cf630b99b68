#!/bin/sh
# The hybrid's split checked end to end (from the repository root, virtualenv active):
#  1. every hybrid variant before (commit 51389b7, the last one with the search inside rl/hybrid.py) and
#     after the split (commit $AFTER, default HEAD), 2 s per cell, on 6 tiny and 4 small instances ->
#     before.jsonl, after.jsonl, summary.md; both from clean snapshots (git archive), not the work tree;
#  2. the default command (the console script's entry, from the after snapshot) on the hard-balance repro
#     (issue 9) at --time-limit 2, 5 and 10 -> repro.txt.
set -eu
out=benchmarks/hybrid-split
AFTER=${AFTER:-HEAD}
old=$(mktemp -d)
new=$(mktemp -d)
git archive 51389b7 rl hybrid_sched solvers | tar -x -C "$old"
git archive "$AFTER" rl hybrid_sched solvers | tar -x -C "$new"
files="$(ls instances/tiny/tiny-*.json | head -6) $(ls instances/small/small-*.json | head -4)"
{ date -u; uptime; echo "before 51389b7, after $(git rev-parse "$AFTER")"; } > "$out/env.txt"
PYTHONPATH="$old" nice -n 5 python "$out/compare.py" "$old" 2 $files > "$out/before.jsonl"
PYTHONPATH="$new" nice -n 5 python "$out/compare.py" "$new" 2 $files > "$out/after.jsonl"
python "$out/summary.py" "$out/before.jsonl" "$out/after.jsonl" > "$out/summary.md"
uptime >> "$out/env.txt"
: > "$out/repro.txt"
for T in 2 5 10; do
  { /usr/bin/time -f "hybrid-sched solve tests/data/repro/hard-balance-8-tasks.json --time-limit $T (console_main of the after snapshot): wall %e s, max RSS %M KiB, exit %x" \
      env PYTHONPATH="$new" python -c "from hybrid_sched.cli import console_main; console_main()" \
      solve tests/data/repro/hard-balance-8-tasks.json --time-limit "$T" > "$old/out.json"; } 2>> "$out/repro.txt" || true
  python -c "import json,sys; d=json.load(open(sys.argv[1])); print('  status', d['status'], 'objective', d['objective'], 'bound', d.get('bound'))" "$old/out.json" >> "$out/repro.txt"
done
uptime >> "$out/repro.txt"
rm -rf "$old" "$new"
