"""The evaluator test's old oracle (commit 5d8fc1b) against the examples pinned since c70bd1a.

Run from the repository root: ``python benchmarks/test-suite/old_oracle_repro.py``.
Prints, per pinned example, what the old and the new oracle return for the two ratio figures.
"""

import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path


def load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


old_src = subprocess.run(["git", "show", "5d8fc1b:tests/hybrid_sched/test_evaluator.py"], capture_output=True,
                         text=True, check=True).stdout
with tempfile.TemporaryDirectory() as tmp:
    old_path = Path(tmp) / "old_test_evaluator.py"
    old_path.write_text(old_src)
    old = load("old_test_evaluator", old_path)
new = load("new_test_evaluator", Path("tests/hybrid_sched/test_evaluator.py"))
for label in ("SUBNORMAL_MAKESPAN", "SUBNORMAL_IDLE", "SUBNORMAL_AVERAGE", "LARGE_VALUES"):
    doc, orders = getattr(new, label)
    try:
        m = old.oracle(doc, orders)["metrics"]
        got_old = f"balance_ratio={m['balance_ratio']!r} throughput_per_hour={m['throughput_per_hour']!r}"
    except ZeroDivisionError as exc:
        got_old = f"ZeroDivisionError: {exc}"
    m = new.oracle(doc, orders)["metrics"]
    print(f"{label}: old oracle {got_old}; new oracle balance_ratio={m['balance_ratio']!r} "
          f"throughput_per_hour={m['throughput_per_hour']!r}")
sys.exit(0)
