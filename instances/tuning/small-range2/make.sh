#!/usr/bin/env bash
# Regenerates instances/tuning/small-range2 (run from the repository root): the sampler of hybrid_sched/suites.py,
# seeds and sizes in hybrid_sched.suites.SUITES["tuning/small-range2"] (python -m hybrid_sched.suites list).
set -euo pipefail
python -m hybrid_sched.suites make tuning/small-range2 instances/tuning/small-range2
