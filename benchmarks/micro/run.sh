#!/bin/bash
# Quick measurements quoted in docs/results.md and docs/rl.md: evaluator throughput, compile time,
# environment throughput, numpy inference time, the demo solve. Each command's output goes to
# benchmarks/micro/<name>.txt with the date, the load average (uptime), the commit and the exact command.
# Run from anywhere: bash benchmarks/micro/run.sh   (ONLY=NAME runs one of them)
cd "$(dirname "$0")/../.." && . .venv/bin/activate
O=benchmarks/micro
run() {
  local name=$1; shift
  [ -n "$ONLY" ] && [ "$ONLY" != "$name" ] && return 0
  {
    echo "# command: $*"
    echo "# start: $(date -u +%FT%TZ)  uptime: $(uptime)"
    echo "# commit: $(git rev-parse --short HEAD) ($(git status --short --untracked-files=no | wc -l) tracked files modified in the working tree)"
    echo "# machine: $(uname -m) $(nproc) CPUs, $(python -V 2>&1)"
    local t0=$(date +%s.%N)
    "$@" 2>&1; local rc=$?
    echo "# end: $(date -u +%FT%TZ)  exit $rc  wall $(python -c "print(round($(date +%s.%N) - $t0, 2))") s  uptime: $(uptime)"
  } > $O/$name.txt
}
run batch-eval nice -n 5 python -m hybrid_sched.batch_eval --bench --seconds 1
run compile-200 nice -n 5 python -m hybrid_sched.generate --bench-compile
run compile-1000 nice -n 5 python -m hybrid_sched.generate --bench-compile --tasks 1000 --agvs 50 --repeats 3
run env-throughput nice -n 5 python -m rl.bench_env --num-envs 256 --steps 200 --pool 200 --seed 0
run inference nice -n 5 python -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json instances/medium/medium-wh40x60-t50a5-s200.json --repeats 4
run demo-solve hybrid-sched solve instances/demo/demo-warehouse.json
# the shipped policy, greedy, on instances larger than its training instances (medium, and the five 200-task ones)
L200=$(mktemp -d) && cp instances/large/*-t200a20-*.json "$L200"/
run generalisation nice -n 5 python -m rl.compare --samples 0 instances/medium "$L200"
rm -rf "$L200"
