#!/usr/bin/env bash
# The test files owned by helper H1 (issue 9, Build item 1), run together with xdist -n 2.
# Usage: bash benchmarks/test-suite/run_h1_files.sh  (from the repository root, venv active)
set -u
date -u +%FT%TZ; uptime; git log --oneline -1
/usr/bin/time -f "wall %e s, user %U s, sys %S s, max RSS %M KB" \
  nice -n 5 python -m pytest -p no:cacheprovider -n 2 -rsf \
  tests/hybrid_sched/test_evaluator.py tests/hybrid_sched/test_generate.py tests/hybrid_sched/test_schemas.py \
  tests/hybrid_sched/test_plot.py tests/hybrid_sched/test_movingai.py tests/solvers/test_contract.py \
  tests/solvers/test_ga.py tests/solvers/test_routing.py tests/solvers/test_local_search.py \
  tests/rl/test_rl_env.py tests/rl/test_rl_solver.py tests/rl/test_np_policy.py tests/rl/test_rl_train.py \
  tests/test_layering.py 2>&1 | tail -4
date -u +%FT%TZ; uptime
