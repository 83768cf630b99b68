#!/bin/sh
# Greedy / batched inference of the shipped policy, the environment loop (old path) and rl.fast_decode (fast path)
# in the same invocations. Run from the repository root: sh benchmarks/rl-inference/run.sh
set -e
out=benchmarks/rl-inference
py="nice -n 10 python"
{ date -u; uptime; } > $out/load.txt
$py -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json instances/medium/medium-wh40x60-t50a5-s200.json \
  --no-torch --env-loop --repeats 7 > $out/greedy.jsonl
uptime >> $out/load.txt
$py benchmarks/rl-inference/breakdown.py instances/large/large-wh100x100-t200a20-s300.json \
  instances/medium/medium-wh40x60-t50a5-s200.json instances/large/large-wh100x100-t1000a50-s400.json \
  --repeats 7 > $out/breakdown.jsonl
uptime >> $out/load.txt
$py -m rl.bench_infer instances/large/large-wh100x100-t1000a50-s400.json --no-torch --repeats 5 > $out/greedy-t1000.jsonl
$py -m rl.bench_infer instances/large/large-wh100x100-t1000a50-s400.json --no-torch --env-loop --repeats 1 \
  > $out/greedy-t1000-env.jsonl
uptime >> $out/load.txt
$py -m rl.bench_infer instances/small/small-05-wh12x16-t12a4-return.json instances/large/large-wh100x100-t200a20-s300.json \
  --no-torch --env-loop --starts 20 --augments 8 --repeats 2 > $out/multistart.jsonl
$py -m rl.bench_infer instances/large/large-wh100x100-t200a20-s300.json --no-torch --env-loop --samples 64 --repeats 2 \
  > $out/sampled.jsonl
uptime >> $out/load.txt
$py -m rl.bench_infer --check-fast instances/small instances/tuning/small instances/medium instances/large \
  > $out/check-fast.jsonl
{ uptime; date -u; } >> $out/load.txt
