"""Turn an instance file into its conflict-aware variant (conflicts.md section 1); used by make.sh.

``python instances/conflicts/avoid.py IN OUT --name NAME [--clearance C]`` reads IN, sets
``constraints.conflicts`` to ``"avoid"`` with the clearance C (default 1) and the name, and writes OUT
the way the generator writes (``instance_to_dict``, one-space indent), then reads it back to validate it.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from hybrid_sched.instance import instance_to_dict, load_instance, read_instance
from hybrid_sched.jsonio import write_json_atomic


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src")
    p.add_argument("out")
    p.add_argument("--name", required=True)
    p.add_argument("--clearance", type=float, default=1.0)
    args = p.parse_args()
    inst = read_instance(args.src)
    inst = replace(inst, name=args.name,
                   constraints=replace(inst.constraints, conflicts="avoid", clearance=args.clearance))
    write_json_atomic(args.out, instance_to_dict(inst))
    load_instance(args.out)  # the avoid rules (distinct starts, no euclidean map) hold


if __name__ == "__main__":
    main()
