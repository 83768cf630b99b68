"""Route enumeration and the set-partitioning CP-SAT model (the strong model of :mod:`solvers.cpsat`).

The objective splits into a *separable* part, a sum over AGVs of what each
route costs on its own (tardiness, mean completion, distance, the range
penalty), and a part that depends on the finishing times ``T_a`` only
(``makespan_w * T_max`` and the soft balance penalty). So:

1. For every AGV (identical AGVs share one enumeration), a labelling
   dynamic programme over (set of tasks served, last task) keeps the route
   prefixes that are not dominated in (completion time, separable cost,
   length when a range limit applies): a prefix that is no later, no costlier
   and no longer is at least as good for every continuation of the regular
   part, since every later time and cost only grows with the completion time.
   Prefixes that cannot beat the incumbent (their cost plus ``makespan_w *
   t`` plus the smallest cost of every task not yet served exceeds the
   incumbent's objective) are dropped. Times follow spec section 3 exactly,
   in floats, with the evaluator's arithmetic.
2. A set-partitioning CP-SAT model picks one column (a route) per AGV so
   that every task is served once; ``T_max = max_a T_a`` is exact. The
   balance penalty is *not* regular (a later ``T_a`` lowers it), so the
   dominance could drop the plan that the balance favours; the master
   therefore prices balance with ``T_avg`` computed from an upper bound of
   the finishing time of each chosen set (the latest finish of any order of
   the set). That makes the master a relaxation: its proven optimum is a
   lower bound of the real optimum. The plan it returns is timed by the
   evaluator; when its real objective meets the bound (every soft balance
   excess is zero, say) it is optimal, otherwise the circuit model continues
   with the bound.

Everything here is private to the ``cpsat`` solver.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hybrid_sched.compiled import CompiledInstance
from hybrid_sched.evaluator import HARD_TOLERANCE

MAX_LABELS = 200_000
"""Give up the enumeration (and fall back to the circuit model) beyond this many prefixes made.

Each label is a short list with its task order (about 0.3 kB), so the cap also bounds the
enumeration's memory (about 60 MB at the default); it is checked as every label is added."""

MAX_COLUMNS = 60_000
"""Give up beyond this many routes per AGV (the set-partitioning model would build too slowly)."""


class TooManyLabels(Exception):
    """The enumeration outgrew its label or route cap, or its deadline."""


@dataclass(frozen=True)
class Column:
    """One route of one AGV: task order, finish ``T``, separable cost, finish upper bound of its set."""

    tasks: tuple[int, ...]
    finish: float
    cost: float
    finish_up: float


def _task_min_cost(ci: CompiledInstance) -> np.ndarray:
    """Smallest separable cost any AGV can incur for each task (earliest completion, loaded leg)."""
    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n, m = ci.num_tasks, ci.num_agvs
    out = np.zeros(n)
    for j in range(n):
        best = math.inf
        for a in range(m):
            sp = ci.speed[a]
            empty_min = min([ci.dist[ci.agv_start[a], ci.pickup[j]]] + [ci.dist[ci.delivery[i], ci.pickup[j]]
                                                                        for i in range(n) if i != j])
            arrive = ci.available_at[a] + empty_min / sp
            start = max(arrive, ci.release[j])
            comp = start + ci.pickup_service[j] + ci.loaded_dist[j] / sp + ci.delivery_service[j]
            cost = obj.mean_completion * comp / n + obj.distance * (empty_min + ci.loaded_dist[j])
            if con.deadlines == "soft" and math.isfinite(ci.due[j]):
                tard = max(0.0, comp - ci.due[j])
                if tard > 0:
                    cost += obj.alpha * ci.weight[j] * tard**obj.k
            best = min(best, cost)
        out[j] = best
    return out


def enumerate_columns(ci: CompiledInstance, agv: int, incumbent: float, deadline_check,
                      max_labels: int = MAX_LABELS, balance_exact: bool = False,
                      max_columns: int = MAX_COLUMNS) -> list[Column]:
    """Non-dominated routes of AGV ``agv`` that could belong to a plan better than ``incumbent``.

    With ``balance_exact`` (soft balance, finite incumbent), a prefix dominates a later one
    only when it is cheaper by at least what the later finish could save on the balance
    penalty, ``phi(dt) = mu ((G + zeta dt / m)^a - G^a)`` with ``G = (incumbent / mu)^(1/a)``
    the largest excess of a plan better than the incumbent (the penalty is convex, the
    finish moves by at most ``dt``, the average by ``dt / m``). Replacing a dominated route
    then never raises the objective, so the kept routes contain an optimal plan and each
    column's finish is exact (``finish_up == finish``).

    Raises
    ------
    TooManyLabels
        When more than ``max_labels`` prefixes are made, more than ``max_columns`` routes are
        kept, or ``deadline_check()`` says stop (checked before every label is extended).
    """
    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n = ci.num_tasks
    speed = float(ci.speed[agv])
    start_key = int(ci.agv_start[agv])
    dist = ci.dist
    pickup, delivery = ci.pickup.tolist(), ci.delivery.tolist()
    release, due = ci.release.tolist(), ci.due.tolist()
    ps, dsv, weight = ci.pickup_service.tolist(), ci.delivery_service.tolist(), ci.weight.tolist()
    loaded = ci.loaded_dist.tolist()
    soft_due = con.deadlines == "soft" and obj.alpha > 0
    hard_due = con.deadlines == "hard"
    wc, wd, wm = obj.mean_completion / n, obj.distance, obj.makespan
    alpha, k = obj.alpha, obj.k
    max_d = float(ci.max_distance[agv])
    track_len = math.isfinite(max_d) and con.mu > 0
    ret_on = con.return_to_start
    min_cost = _task_min_cost(ci)
    full = (1 << n) - 1
    rest_lb = {}

    def rest(mask: int) -> float:
        v = rest_lb.get(mask)
        if v is None:
            v = float(sum(min_cost[j] for j in range(n) if not mask >> j & 1))
            rest_lb[mask] = v
        return v

    limit = incumbent * (1 + 1e-9) + 1e-9 if math.isfinite(incumbent) else math.inf
    if balance_exact:
        g_cap = (incumbent / con.mu) ** (1 / con.a)
        zm = con.zeta / ci.num_agvs

        def phi(dt: float) -> float:
            return con.mu * ((g_cap + zm * dt) ** con.a - g_cap**con.a) * (1 + 1e-9) + 1e-12
    else:
        def phi(dt: float) -> float:
            return 0.0

    def extend(t, pos, j):
        arrive = t + dist[pos, pickup[j]] / speed
        st = arrive if arrive > release[j] else release[j]
        comp = st + ps[j] + loaded[j] / speed + dsv[j]
        return comp, float(dist[pos, pickup[j]] + loaded[j])

    # labels[(mask, last)] = list of (t, cost, length, order)
    labels: dict[tuple[int, int], list] = {}
    frontier: list[tuple[int, int]] = []
    t0 = float(ci.available_at[agv])
    count = 0

    def add(key, lab) -> bool:
        # lab = [t, cost, length, order, slack]; slack: how much later than t any prefix this
        # label dominates (directly or through others) completes. Continuations are monotone and
        # 1-Lipschitz in t, so a dominated prefix never finishes later than the kept one + slack.
        lst = labels.setdefault(key, [])
        t, c, d = lab[0], lab[1], lab[2]
        for o in lst:
            if o[0] <= t and o[1] + phi(t - o[0]) <= c and (not track_len or o[2] <= d):
                o[4] = max(o[4], t + lab[4] - o[0])
                return False
        keep = []
        for o in lst:
            if t <= o[0] and c + phi(o[0] - t) <= o[1] and (not track_len or d <= o[2]):
                lab[4] = max(lab[4], o[0] + o[4] - t)
            else:
                keep.append(o)
        keep.append(lab)
        lst[:] = keep
        return True

    def cost_of(c, comp, j, leg):
        c += wc * comp + wd * leg
        if soft_due and due[j] < math.inf:
            tard = comp - due[j]
            if tard > 0:
                c += alpha * weight[j] * tard**k
        return c

    for j in range(n):
        comp, leg = extend(t0, start_key, j)
        if hard_due and comp - due[j] > HARD_TOLERANCE * max(1.0, due[j]):
            continue
        c = cost_of(0.0, comp, j, leg)
        mask = 1 << j
        if c + wm * comp + rest(mask) > limit:
            continue
        if add((mask, j), [comp, c, leg, (j,), 0.0]):
            count += 1
            if count > max_labels:
                raise TooManyLabels(f"{count} labels")
    frontier = sorted(labels.keys(), key=lambda kv: bin(kv[0]).count("1"))
    # breadth by set size: every prefix of size s is final before size s + 1 is built
    by_size: dict[int, list] = {1: list(labels.keys())}
    for size in range(1, n):
        keys = by_size.get(size, [])
        nxt = set()
        for key in keys:
            if deadline_check():
                raise TooManyLabels("deadline")
            mask, last = key
            pos = delivery[last]
            for lab in labels.get(key, ()):
                if deadline_check():
                    raise TooManyLabels("deadline")
                t, c, d, order, slack = lab
                for j in range(n):
                    if mask >> j & 1:
                        continue
                    comp, leg = extend(t, pos, j)
                    if hard_due and comp - due[j] > HARD_TOLERANCE * max(1.0, due[j]):
                        continue
                    c2 = cost_of(c, comp, j, leg)
                    m2 = mask | 1 << j
                    if c2 + wm * comp + rest(m2) > limit:
                        continue
                    if add((m2, j), [comp, c2, d + leg, order + (j,), slack]):
                        count += 1
                        nxt.add((m2, j))
                        if count > max_labels:
                            raise TooManyLabels(f"{count} labels")
        by_size[size + 1] = list(nxt)
    del frontier, full

    # close every prefix: return leg, range penalty; finish upper bound per set
    cols: dict[int, list] = {}
    for (mask, last), lst in labels.items():
        if deadline_check():
            raise TooManyLabels("deadline")
        pos = delivery[last]
        back = float(dist[pos, start_key]) if ret_on else 0.0
        for t, c, d, order, slack in lst:
            fin = t + back / speed
            cost = c + wd * back
            length = d + back
            if track_len and length > max_d:
                cost += con.mu * (length - max_d) ** con.a
            if cost + wm * fin + rest(mask) > limit:
                continue
            cols.setdefault(mask, []).append([fin, cost, order, slack])
    out = []
    for mask, lst in cols.items():
        # finishing times are final now: keep the (finish, cost) Pareto front of the set
        lst.sort(key=lambda r: (r[0], r[1]))
        front: list = []
        for item in lst:
            keeper = None
            for f in reversed(front):
                # no later, and cheaper by what the later finish could save on the balance
                if f[1] + phi(item[0] - f[0]) <= item[1] * (1 + 1e-12) + 1e-12:
                    keeper = f
                    break
            if keeper is not None:
                keeper[3] = max(keeper[3], item[0] + item[3] - keeper[0])
            else:
                front.append(item)
        up = _latest_finish(ci, agv, mask)
        for fin, cost, order, slack in front:
            out.append(Column(order, fin, cost, fin if balance_exact else max(fin, min(up, fin + slack))))
        if len(out) > max_columns:
            raise TooManyLabels(f"more than {max_columns} routes")
        if deadline_check():
            raise TooManyLabels("deadline")
    return out


def _latest_finish(ci: CompiledInstance, agv: int, mask: int) -> float:
    """An upper bound of the finish of any order of the set ``mask`` (every step at its worst)."""
    inst = ci.instance
    n = ci.num_tasks
    tasks = [j for j in range(n) if mask >> j & 1]
    speed = float(ci.speed[agv])
    keys = [int(ci.agv_start[agv])] + [int(ci.delivery[i]) for i in tasks]
    t = max([float(ci.available_at[agv])] + [float(ci.release[j]) for j in tasks])
    for j in tasks:
        worst_empty = max(float(ci.dist[u, ci.pickup[j]]) for u in keys)
        t += worst_empty / speed + ci.pickup_service[j] + ci.loaded_dist[j] / speed + ci.delivery_service[j]
    if inst.constraints.return_to_start:
        t += max(float(ci.dist[ci.delivery[j], ci.agv_start[agv]]) for j in tasks) / speed
    return t * (1 + 1e-12) + 1e-12


@dataclass
class MasterResult:
    """What the set-partitioning model found: CP-SAT status name, routes, a proven lower bound."""

    cp_status: str
    routes: tuple[tuple[int, ...], ...] | None
    bound: float | None
    model_objective: float | None
    num_columns: int
    wall_s: float
    deterministic_time: float


def solve_master(ci: CompiledInstance, columns: list[list[Column]], groups: list[list[int]],
                 parameters: dict, incumbent: float = math.inf, deadline: float | None = None) -> MasterResult:
    """Pick one column per AGV covering every task once, minimising the relaxed objective.

    ``groups`` partitions the AGVs into groups of identical ones (same start, speed,
    availability, range), which share ``columns[group[0]]``.

    Every quantity that raises the objective is rounded down to integers and the
    finish upper bounds (which lower the balance excess) are rounded up, so the
    integer objective of any plan is at most its real objective: the proven
    bound, divided by the cost scale, is a lower bound of the real optimum.
    """
    from ortools.sat.python import cp_model

    inst = ci.instance
    obj, con = inst.objective, inst.constraints
    n, m = ci.num_tasks, ci.num_agvs
    bal_soft = con.balance == "soft" and con.mu > 0 and m > 1
    bal_hard = con.balance == "hard" and m > 1
    h_real = max([c.finish_up for cols in columns for c in cols] + [float(ci.available_at.max()), 1.0])
    max_cost = max([c.cost for cols in columns for c in cols] + [1.0])
    top = m * max_cost + obj.makespan * h_real + (incumbent if math.isfinite(incumbent) else 0.0) + 1.0
    qc = 10 ** max(0, math.floor(math.log10(1e15 / top)))
    md = cp_model.CpModel()
    zf = Fraction(con.zeta).limit_denominator(10**4)
    zn, zd = zf.numerator, zf.denominator
    if zn / zd < con.zeta:  # keep zeta_model >= zeta: the balance excess is then not overestimated
        zn += 1
    qt = 10 ** max(0, math.floor(math.log10(1e9 / h_real)))
    if bal_soft and con.a == 1:
        # keep the balance coefficient mu * qc / (qt zd m) above 1e6, so flooring it loses little
        qt = min(qt, 10 ** max(0, math.floor(math.log10(con.mu * qc / (1e6 * zd * m)))))
    # soft balance with a != 1: the excess in coarse steps of s ticks (rounded down: a relaxation),
    # capped by the incumbent (a better plan has mu * excess^a <= incumbent)
    g_cap_real = (incumbent / con.mu) ** (1 / con.a) * 1.01 + 1e-6 if bal_soft and math.isfinite(incumbent) else h_real
    avail = [math.floor(float(a) * qt) for a in ci.available_at]

    # one set of column literals per group of identical AGVs (``groups`` partitions the AGVs),
    # at most one chosen column per AGV of the group: no copies, no symmetric solutions
    W = cp_model.LinearExpr.weighted_sum
    z = []
    covers: list[list] = [[] for _ in range(n)]
    obj_terms = []
    t_hi_all = max(math.floor(h_real * qt), max(avail)) + 1
    tmax = md.new_int_var(max(avail), t_hi_all, "Tmax")  # an idle AGV finishes at its availability
    tup_sum = []  # (constant, literals, coefficients) of sum_a Tup[a]
    for gi, members in enumerate(groups):
        cols = columns[members[0]]
        lits = [md.new_bool_var(f"z[{gi},{c}]") for c in range(len(cols))]
        z.append(lits)
        if len(members) == 1:
            md.add_at_most_one(lits)
        else:
            if lits:
                md.add(W(lits, [1] * len(lits)) <= len(members))
        av = avail[members[0]]
        for lit, col in zip(lits, cols):
            for j in col.tasks:
                covers[j].append(lit)
            obj_terms.append((math.floor(col.cost * qc), lit))
        # Tmax >= the finish of every chosen route (a relaxation: the model may take the max)
        fins = [math.floor(col.finish * qt) for col in cols]
        if lits and len(members) == 1:
            md.add(tmax >= av + W(lits, [f - av for f in fins]))  # one route at most: exact and LP-tight
        elif lits:
            for lit, fin in zip(lits, fins):
                if fin > max(avail):
                    md.add(tmax >= fin).only_enforce_if(lit)
            md.add(len(members) * tmax >= W(lits, fins))  # the chosen finishes average below the max
        up = [math.ceil(col.finish_up * qt) - av for col in cols]
        tup_sum.append((len(members) * av, lits, up))
    for j in range(n):
        md.add_exactly_one(covers[j])
    expr = cp_model.LinearExpr.weighted_sum([lit for c, lit in obj_terms if c], [c for c, lit in obj_terms if c])
    if obj.makespan > 0:
        expr += math.floor(obj.makespan * qc / qt) * tmax
    if bal_soft or bal_hard:
        tup_total = sum(c for c, _, _ in tup_sum) + W([x for _, ls, _ in tup_sum for x in ls],
                                                       [u for _, _, us in tup_sum for u in us])
        excess = zd * m * tmax - zn * tup_total
    if bal_hard:
        slack = math.ceil(HARD_TOLERANCE * h_real * qt * zd * m) + zd * m
        md.add(excess <= slack)
    if bal_soft:
        unit = qt * zd * m  # excess ticks per time unit
        g_hi = min(zd * m * t_hi_all, math.ceil(g_cap_real * unit) + 1)
        if con.a == 1:
            g = md.new_int_var(0, g_hi, "excess")
            # the signed excess as its own variable: an add_max_equality over a weighted sum of
            # column literals makes CP-SAT's presolve build the exact domain of the sum
            # (exponential in the literals)
            signed = md.new_int_var(-zn * m * (t_hi_all + 1), zd * m * t_hi_all, "signed_excess")
            md.add(signed == excess)
            md.add_max_equality(g, [signed, 0])
            expr += math.floor(con.mu * qc / unit) * g
        elif float(con.a).is_integer():
            k = int(con.a)
            # the excess in steps of 1 / r time units (r a power of ten dividing qt), with r as
            # large as keeps the coefficient mu qc / r^k an integer >= 1 (exact for decimal mu)
            r = 1
            while r * 10 <= qt and Fraction(repr(float(con.mu))) * qc / (r * 10) ** k >= 1:
                r *= 10
            step = (qt // r) * zd * m
            gc_hi = g_hi // step + 1
            gc = md.new_int_var(0, gc_hi, "excess_steps")
            md.add(step * gc >= excess - step + 1)  # gc >= ceil((excess - step + 1) / step): step * gc <= excess
            cur = gc
            for i in range(2, k + 1):
                nxt = md.new_int_var(0, gc_hi**i, f"excess_steps^{i}")
                md.add_multiplication_equality(nxt, [cur, gc])
                cur = nxt
            expr += math.floor(Fraction(repr(float(con.mu))) * qc / r**k) * cur
        # other exponents: the balance term is dropped (a relaxation, the bound stays valid)
    md.minimize(expr)

    solver = cp_model.CpSolver()
    # presolve's probing of the many column literals (through the linear finish-time sums) costs
    # more than the whole search; the set-partitioning model needs none of it
    solver.parameters.cp_model_presolve = False
    for key, value in parameters.items():
        setattr(solver.parameters, key, value)
    # one worker: its LP-guided search proves these models fastest, and with two workers
    # (measured on instances/small) a solve overran its time limit by 40 s
    solver.parameters.num_workers = 1
    if deadline is not None:  # building the model took time: what is left of the budget now
        left = max(0.001, deadline - time.monotonic())
        solver.parameters.max_time_in_seconds = min(solver.parameters.max_time_in_seconds, left)
    code = solver.solve(md)
    name = solver.status_name(code)
    routes = None
    bound = None
    model_obj = None
    if code in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        out: list[tuple[int, ...]] = [()] * m
        for gi, members in enumerate(groups):
            chosen = sorted(col.tasks for lit, col in zip(z[gi], columns[members[0]]) if solver.boolean_value(lit))
            for a, order in zip(members, chosen):
                out[a] = tuple(order)
        routes = tuple(out)
        model_obj = solver.objective_value / qc
        bound = solver.best_objective_bound / qc
    elif code == cp_model.INFEASIBLE:
        bound = math.inf
    return MasterResult(name, routes, bound, model_obj, sum(len(c) for c in columns), solver.wall_time,
                        solver.deterministic_time)
