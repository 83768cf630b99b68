#!/bin/bash
# The small-2s and medium-large runs of this folder (the tiny-2s run is the same command on instances/tiny).
cd "$(dirname "$0")/../.." && . .venv/bin/activate
O=benchmarks/hybrid-final
run() {
  echo "$(date -u +%FT%TZ) load=$(cut -d' ' -f1-3 /proc/loadavg) commit=$(git rev-parse --short HEAD) $*" >> $O/commands.txt
  "$@"; local rc=$?
  echo "$(date -u +%FT%TZ) load=$(cut -d' ' -f1-3 /proc/loadavg) done (exit $rc)" >> $O/commands.txt
}
run hybrid-sched bench instances/small --solvers hybrid,ls,cpsat,routing --time-limit 2 --seeds 1 --jobs 2 --workers 1 --reference instances/small/optima.csv --out $O/small-2s --no-progress
run hybrid-sched bench instances/medium instances/large --solvers hybrid,hybrid-rl,hybrid-rl-qp,hybrid-rl-mip,hybrid-nomip,ls,cpsat,routing,ga,rule --time-limit 1,10 --seeds 1 --jobs 2 --workers 1 --out $O/medium-large --no-progress
