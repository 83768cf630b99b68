"""Per model of an rl.eval_suite CSV: rl and greedy mean / max gap to the optima, and rl against the first model
instance by instance (wins / ties / losses, geometric mean ratio).

``python benchmarks/rl-range-features/summary.py FILE.csv [...]``"""

import csv
import math
import sys

for path in sys.argv[1:]:
    rows = list(csv.DictReader(open(path, encoding="utf-8")))
    models = list(dict.fromkeys(r["model"] for r in rows))
    by = {m: {r["instance"]: r for r in rows if r["model"] == m} for m in models}
    base = by[models[0]]
    print(path)
    for m in models:
        rs = by[m].values()
        gap = [float(r["rl"]) / float(r["optimum"]) - 1 for r in rs]
        ggap = [float(r["greedy"]) / float(r["optimum"]) - 1 for r in rs]
        wins = ties = losses = 0
        logs = []
        for name, r in by[m].items():
            a, b = float(r["rl"]), float(base[name]["rl"])
            wins += a < b - 1e-9 * abs(b)
            losses += a > b + 1e-9 * abs(b)
            ties += abs(a - b) <= 1e-9 * abs(b)
            logs.append(math.log(a / b))
        samples = sorted(int(r["rl_samples_run"]) for r in rs)
        print(f"  {m}: rl mean {100 * sum(gap) / len(gap):.2f} % max {100 * max(gap):.1f} %, greedy mean "
              f"{100 * sum(ggap) / len(ggap):.1f} %, vs first {wins}/{ties}/{losses} "
              f"({math.exp(sum(logs) / len(logs)):.4f}x), median samples {samples[len(samples) // 2]}, "
              f"worse than rule {sum(r['rl_worse_than_rule'] == 'True' for r in rs)}")
