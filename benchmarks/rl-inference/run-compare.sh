#!/bin/sh
# The whole decode call, the tree at the start of this work (OLD, a git worktree) against this tree, in turn in one
# invocation per line (benchmarks/rl-inference/compare.py). Run from the repository root:
#   OLD=/tmp/old-tree BASE=/tmp/base-tree sh benchmarks/rl-inference/run-compare.sh
# BASE (optional): this tree with rl/env.py and rl/fast_decode.py as in OLD (only this work's files differ).
set -e
out=benchmarks/rl-inference
py="nice -n 10 python"
cmp="$py $out/compare.py --old $OLD"
big=instances/large/large-wh100x100-t200a20-s300.json
{ date -u; uptime; } > $out/load-compare.txt
$cmp $big instances/medium/medium-wh40x60-t50a5-s200.json --repeats 9 > $out/compare-greedy.jsonl
uptime >> $out/load-compare.txt
$cmp instances/large/large-wh100x100-t1000a50-s400.json --repeats 7 > $out/compare-t1000.jsonl
uptime >> $out/load-compare.txt
$cmp $big --mode starts --starts 20 --augments 8 --repeats 7 > $out/compare-starts.jsonl
uptime >> $out/load-compare.txt
$cmp $big --mode starts --starts 8 --augments 1 --repeats 7 > $out/compare-starts8.jsonl
$cmp $big --mode samples --samples 64 --repeats 7 > $out/compare-samples.jsonl
uptime >> $out/load-compare.txt
$cmp $big --mode cold --repeats 7 > $out/compare-cold.jsonl
if [ -n "$BASE" ]; then
  $py $out/compare.py --old $BASE $big --repeats 9 > $out/compare-base-greedy.jsonl
  $py $out/compare.py --old $BASE $big --mode cold --repeats 7 > $out/compare-base-cold.jsonl
fi
uptime >> $out/load-compare.txt
$py -m rl.bench_infer --check-fast instances/small instances/tuning/small instances/medium instances/large \
  > $out/check-fast-2.jsonl
{ uptime; date -u; } >> $out/load-compare.txt
