#!/usr/bin/env bash
# Regenerates instances/tuning/t200 (run from the repository root): the sampler of hybrid_sched/suites.py,
# seeds and sizes in hybrid_sched.suites.SUITES["tuning/t200"] (python -m hybrid_sched.suites list).
set -euo pipefail
python -m hybrid_sched.suites make tuning/t200 instances/tuning/t200
