#!/bin/bash
# hybrid and its strongest parts against the reference solvers at 60 s on instances/large (issue 5, "60 s on large")
cd "$(dirname "$0")/../.." && . .venv/bin/activate
O=benchmarks/hybrid-final
CMD="hybrid-sched bench instances/large --solvers hybrid,hybrid-rl-mip,ls,cpsat,routing,ga --time-limit 60 --seeds 1 --jobs 2 --workers 1 --out $O/large-60s --no-progress"
echo "$(date -u +%FT%TZ) load=$(cut -d' ' -f1-3 /proc/loadavg) commit=$(git rev-parse --short HEAD) $CMD" >> $O/commands.txt
$CMD; rc=$?
echo "$(date -u +%FT%TZ) load=$(cut -d' ' -f1-3 /proc/loadavg) done (exit $rc)" >> $O/commands.txt
