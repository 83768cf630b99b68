#!/usr/bin/env bash
# Regenerates instances/test/t50 (run from the repository root): the sampler of hybrid_sched/suites.py,
# seeds and sizes in hybrid_sched.suites.SUITES["test/t50"] (python -m hybrid_sched.suites list).
set -euo pipefail
python -m hybrid_sched.suites make test/t50 instances/test/t50
