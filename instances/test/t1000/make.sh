#!/usr/bin/env bash
# Regenerates instances/test/t1000 (run from the repository root): the sampler of hybrid_sched/suites.py,
# seeds and sizes in hybrid_sched.suites.SUITES["test/t1000"] (python -m hybrid_sched.suites list).
set -euo pipefail
python -m hybrid_sched.suites make test/t1000 instances/test/t1000
