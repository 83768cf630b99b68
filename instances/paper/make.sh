#!/usr/bin/env bash
# Regenerates instances/paper (run from the repository root): the paper scenario of
# /work/shared/spec/ippo.md section 4 (`--preset paper`), tasks in {3,5,10,15,20}, seeds 0-3.
set -euo pipefail
for n in 3 5 10 15 20; do
  hybrid-sched generate --preset paper --tasks "$n" --seed 0 --count 4 --out-dir instances/paper
done
