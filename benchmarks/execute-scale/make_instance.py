"""Build the scale instance: 1,000 tasks x 100 AGVs on the MovingAI warehouse map, conflicts "avoid".

The 1,000 rows of scenario random-1 are the tasks and the starts of the first 100 rows of random-2 the
AGV starts (one scenario file has 1,000 rows, one short of 1,100), through hybrid_sched.movingai.convert
with its defaults (seed 11). Usage: python make_instance.py MAPF_WAREHOUSE_DIR OUT.json [--agvs M --tasks N]
"""

import argparse
import json
from pathlib import Path

from hybrid_sched.movingai import ConvertConfig, convert, read_map, read_scenario

p = argparse.ArgumentParser()
p.add_argument("dir")
p.add_argument("out")
p.add_argument("--agvs", type=int, default=100)
p.add_argument("--tasks", type=int, default=1000)
p.add_argument("--seed", type=int, default=11)
args = p.parse_args()
d = Path(args.dir)
mp = read_map(d / "warehouse-10-20-10-2-1.map")
scen = d / "scen-random" / "warehouse-10-20-10-2-1-random-{}.scen"
rows = list(read_scenario(str(scen).format(1), mp))[: args.tasks]
k = 2
while len(rows) < args.tasks + args.agvs:  # AGV starts from the next scenario files
    more = list(read_scenario(str(scen).format(k), mp))
    rows += more[: args.tasks + args.agvs - len(rows)]
    k += 1
cfg = ConvertConfig(num_tasks=args.tasks, num_agvs=args.agvs, seed=args.seed,
                    name=f"mai-wh-t{args.tasks}a{args.agvs}-s{args.seed}")
doc = convert(mp, rows, cfg)
doc["constraints"]["conflicts"] = "avoid"
Path(args.out).write_text(json.dumps(doc))
