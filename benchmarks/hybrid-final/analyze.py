"""The issue-5 must-show figures of the hybrid solver, read off bench ``results.jsonl`` files.

``python benchmarks/hybrid-final/analyze.py [DIR]`` prints, from
``small-2s/results.jsonl`` and ``medium-large/results.jsonl`` in ``DIR`` (default: the
folder of this file):

- small at 2 s: gap of every solver to ``instances/small/optima.csv`` (mean, max,
  cells over 3 %, proven optima);
- medium and large at each time limit: mean objective per solver, and the
  hybrid's wins / ties / losses against ``cpsat`` and ``routing`` per instance
  (relative tie tolerance 1e-9, as in ``hybrid_sched.bench``), with the ties at
  a trivial makespan lower bound counted separately;
- tiny at 2 s (``tiny-2s``): the same gap table;
- hard constraints: cells of instances with hard balance or hard deadlines where
  ``cpsat`` returned a valid schedule, and whether each hybrid variant did (and
  what the hybrid says where ``cpsat`` proved infeasibility);
- wall time per cell (max over cells of ``wall_s / time_limit_s``);
- LNS: tries / accepted moves / gain per neighbourhood strategy, summed over
  the hybrid's cells.

No figure is typed in by hand: the markdown report quotes this output.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
TIE = 1e-9


def _load(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _valid(rec: dict) -> bool:
    return rec.get("status") in ("optimal", "feasible") and rec.get("objective") is not None


def small(records: list[dict], suite: str = "small") -> None:
    from hybrid_sched.references import read_optima

    opt = read_optima(ROOT / "instances" / suite / "optima.csv")
    by = defaultdict(list)
    for r in records:
        if _valid(r) and r["instance"] in opt:
            o = opt[r["instance"]]
            by[(r["solver"], r["time_limit_s"])].append((100 * (r["objective"] - o) / max(1.0, abs(o)), r))
    print(f"## {suite}: gap to the proven optimum (%), cells with a valid schedule")
    print("| solver | T | cells | mean gap | max gap | cells > 3 % | cells > 1 % | claimed optimal | max wall / T |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (s, t), rows in sorted(by.items()):
        g = [x for x, _ in rows]
        worst = max(rows, key=lambda x: x[0])
        print(f"| {s} | {t:g} | {len(g)} | {sum(g) / len(g):.3f} | {max(g):.3f} ({worst[1]['instance']}) | "
              f"{sum(x > 3 for x in g)} | {sum(x > 1 for x in g)} | {sum(r['status'] == 'optimal' for _, r in rows)} | "
              f"{max(r['wall_s'] / t for _, r in rows):.2f} |")
    print()


def _makespan_lb(path: str) -> float | None:
    """max_j of the earliest completion of j alone (valid lower bound when the objective is makespan only)."""
    from hybrid_sched.instance import load_instance

    ci = load_instance(ROOT / path)
    o = ci.instance.objective
    if not (o.makespan == 1.0 and o.mean_completion == 0 and o.distance == 0):
        return None
    return max(min(max(ci.release[j], ci.available_at[a] + ci.dist[ci.agv_start[a], ci.pickup[j]] / ci.speed[a])
                   + ci.pickup_service[j] + ci.loaded_dist[j] / ci.speed[a] + ci.delivery_service[j]
                   for a in range(ci.num_agvs)) for j in range(ci.num_tasks))


def medium_large(records: list[dict]) -> None:
    cells = {(r["suite"], r["time_limit_s"], r["solver"], r["instance"]): r for r in records}
    suites = sorted({(r["suite"], r["time_limit_s"]) for r in records})
    solvers = sorted({r["solver"] for r in records})
    print("## medium / large: mean objective (valid cells; n = cells)")
    print("| suite | T | " + " | ".join(solvers) + " |")
    print("|---|---|" + "---|" * len(solvers))
    for suite, t in suites:
        row = []
        for s in solvers:
            v = [r["objective"] for (su, tt, ss, _), r in cells.items() if (su, tt, ss) == (suite, t, s) and _valid(r)]
            row.append(f"{sum(v) / len(v):.1f} (n={len(v)})" if v else "-")
        print(f"| {suite} | {t:g} | " + " | ".join(row) + " |")
    print()
    lbs: dict[str, float | None] = {}
    print("## hybrid variants against cpsat and routing, per instance (win = lower objective)")
    print("| suite | T | solver | vs | wins | ties (at a makespan lower bound) | losses | win share |")
    print("|---|---|---|---|---|---|---|---|")
    for scope in [(s,) for s in ("medium", "large")] + [("medium", "large")]:
        for t in sorted({tt for _, tt in suites}):
            for s in [x for x in solvers if x.startswith("hybrid")]:
                for ref in ("cpsat", "routing"):
                    w = ti = ti_lb = lo = 0
                    for (su, tt, ss, inst), r in cells.items():
                        if su not in scope or tt != t or ss != s:
                            continue
                        other = cells.get((su, tt, ref, inst))
                        if other is None:
                            continue
                        a = r["objective"] if _valid(r) else float("inf")
                        b = other["objective"] if _valid(other) else float("inf")
                        tol = TIE * max(1.0, abs(a), abs(b)) if a < float("inf") and b < float("inf") else 0.0
                        if a < b - tol:
                            w += 1
                        elif b < a - tol:
                            lo += 1
                        else:
                            ti += 1
                            if inst not in lbs:
                                lbs[inst] = _makespan_lb(r["instance_path"])
                            if lbs[inst] is not None and a <= lbs[inst] * (1 + 1e-9):
                                ti_lb += 1
                    n = w + ti + lo
                    if n:
                        print(f"| {'+'.join(scope)} | {t:g} | {s} | {ref} | {w} | {ti} ({ti_lb}) | {lo} | "
                              f"{w / n:.0%} |")
    print()


def hard(records: list[dict]) -> None:
    from hybrid_sched.instance import read_instance

    hard_cache: dict[str, bool] = {}
    ok = bad = 0
    lines = []
    for r in records:
        p = r["instance_path"]
        if p not in hard_cache:
            c = read_instance(ROOT / p).constraints
            hard_cache[p] = c.balance == "hard" or c.deadlines == "hard"
        if not hard_cache[p] or not r["solver"].startswith("hybrid"):
            continue
        ref = [x for x in records if x["instance_path"] == p and x["solver"] == "cpsat"
               and x["time_limit_s"] == r["time_limit_s"]]
        if ref and _valid(ref[0]):
            if _valid(r) and not r["violations"]:
                ok += 1
            else:
                bad += 1
                lines.append(f"  {r['solver']} {r['instance']} T={r['time_limit_s']}: {r['status']} "
                             f"{r['violations'][:2]}")
    print(f"## hard constraints: hybrid cells on instances with hard balance or hard deadlines where cpsat "
          f"found a valid schedule: {ok} valid, {bad} not")
    inf = [(r["solver"], r["instance"], r["status"]) for r in records if r["solver"].startswith("hybrid")
           and any(x["instance"] == r["instance"] and x["solver"] == "cpsat" and x["status"] == "infeasible"
                   for x in records)]
    for solver, inst, status in inf:
        lines.append(f"  cpsat proved {inst} infeasible; {solver} says {status}")
    print("\n".join(lines))
    print()


def lns(records: list[dict]) -> None:
    tot: dict[tuple, list[float]] = defaultdict(lambda: [0, 0, 0.0])
    for r in records:
        st = r.get("stats") or {}
        for strategy, rec in (st.get("lns") or {}).items():
            k = (r["solver"], r["suite"], r["time_limit_s"], strategy)
            tot[k][0] += rec["tries"]
            tot[k][1] += rec["accepted"]
            tot[k][2] += rec["gain"]
    print("## LNS strategies (summed over cells)")
    print("| solver | suite | T | strategy | tries | accepted | accept rate | objective gain |")
    print("|---|---|---|---|---|---|---|---|")
    for (s, su, t, strategy), (a, b, g) in sorted(tot.items()):
        if a:
            print(f"| {s} | {su} | {t:g} | {strategy} | {a} | {b} | {b / a:.0%} | {g:.1f} |")
    print()


def main() -> int:
    sys.path.insert(0, str(ROOT))
    base = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else HERE
    sm = _load(base / "small-2s" / "results.jsonl")
    ti = _load(base / "tiny-2s" / "results.jsonl")
    ml = _load(base / "medium-large" / "results.jsonl")
    small(sm)
    small(ti, "tiny")
    medium_large(ml)
    hard(ti + sm + ml)
    lns(sm + ml)
    walls = [r["wall_s"] / r["time_limit_s"] for r in sm + ml if r["solver"].startswith("hybrid")]
    if walls:
        print(f"hybrid cells: max wall_s / T = {max(walls):.2f} over {len(walls)} cells")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
