"""QP repair of a soft task-to-AGV allocation (OSQP, imported lazily).

Given a soft allocation ``P`` (``n`` tasks x ``m`` AGVs, rows summing to 1,
e.g. how often each task went to each AGV across the policy's rollouts),
:func:`repair_allocation` solves the convex projection

.. math::

    \\min_X \\; \\|X - P\\|_F^2 + \\lambda\\, c \\cdot X + \\rho\\,(\\textstyle\\sum s^{bal} + \\sum s^{due})

    \\text{s.t.}\\; \\sum_a X_{ja} = 1,\\quad 0 \\le X \\le 1,\\quad
    W_a \\le \\zeta \\bar W + s^{bal}_a,\\quad
    \\sum_{j: d_j \\le d} w_{ja} X_{ja} \\le d - r_a + s^{due}_{a,d},\\quad s \\ge 0

and rounds ``X`` to an allocation (argmax per task).

What it models
    ``w[j, a]``, the estimated work of task ``j`` on AGV ``a``: pickup and
    delivery services, the loaded leg ``ci.loaded_dist[j] / speed[a]`` and an
    empty approach leg ``min(dist(start_a, pickup_j), min_i dist(delivery_i,
    pickup_j)) / speed[a]`` (the cheapest way any route could reach the
    pickup). The linear price ``c[j, a] = (w[j, a] + dist(start_a, pickup_j) /
    speed[a]) / mean(w)`` adds the empty leg from the AGV's start as a rough
    term (it is paid only by the first task of a route, but the QP cannot know
    which one that is). ``W_a = available_at[a] + sum_j w[j, a] X[j, a]`` is
    the estimated workload; the balance row is the spec's ``zeta`` ratio made
    linear (``W_a <= zeta * mean_b W_b``). The due-time capacity rows say
    that the work of the tasks due by ``d`` placed on ``a`` must fit between
    the AGV's availability ``r_a`` and ``d``, a necessary condition for
    meeting every deadline if the AGV never idled and travelled only the
    cheapest approaches.

What it approximates
    Sequence-dependent empty travel (replaced by the cheapest approach),
    release times and idling (ignored), the return leg, range limits and the
    objective itself (only the evaluator computes it): the QP is a heuristic
    projection, not a relaxation with a bound. Balance and due rows are soft
    (slacks priced at ``rho``), so the QP is always feasible; the returned
    slacks say how far the relaxation had to bend them (0 when it did not).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance

logger = logging.getLogger(__name__)

SLACK_PRICE = 1e3
"""``rho``: price of one unit of (relative) balance or due-capacity slack."""


@dataclass(frozen=True)
class QpRepair:
    """Result of :func:`repair_allocation`.

    Attributes
    ----------
    x
        The relaxed allocation (``n x m``), rows summing to 1.
    allocation
        ``allocation[j]``: the AGV of task ``j`` after rounding (argmax per row).
    work
        ``w[j, a]``, the estimated work (time units).
    workload
        ``W_a`` of ``x`` (time units).
    balance_slack, due_slack
        The slacks of the balance and due-capacity rows (time units; 0 = held).
    status
        OSQP's status string.
    """

    x: np.ndarray
    allocation: np.ndarray
    work: np.ndarray
    workload: np.ndarray
    balance_slack: np.ndarray
    due_slack: np.ndarray
    status: str


def estimated_work(ci: CompiledInstance) -> tuple[np.ndarray, np.ndarray]:
    """``(w, start_leg)``: estimated work of task ``j`` on AGV ``a`` and the empty leg from ``a``'s start."""
    n, m = ci.num_tasks, ci.num_agvs
    speed = np.asarray(ci.speed, dtype=float)
    start_leg = ci.dist[np.ix_(ci.agv_start, ci.pickup)].T  # n x m lengths
    between = ci.dist[np.ix_(ci.delivery, ci.pickup)].astype(float)  # i -> j
    if n > 1:
        np.fill_diagonal(between, np.inf)
        approach = np.minimum(start_leg, between.min(axis=0)[:, None])
    else:
        approach = start_leg
    proc_len = np.asarray(ci.loaded_dist, dtype=float)[:, None]
    service = (np.asarray(ci.pickup_service, dtype=float) + np.asarray(ci.delivery_service, dtype=float))[:, None]
    w = service + (proc_len + approach) / speed[None, :]
    return w, start_leg / speed[None, :]


def repair_allocation(ci: CompiledInstance, p: np.ndarray, *, price_weight: float = 0.1,
                      zeta: float | None = None, due_rows: bool = True) -> QpRepair:
    """Project the soft allocation ``p`` onto the relaxation and round it; see the module docstring.

    Parameters
    ----------
    p
        ``n x m`` soft allocation (non-negative; rows are normalised here).
    price_weight
        ``lambda``, weight of the linear work prices against the distance to ``p``.
    zeta
        Balance ratio (default: the instance's ``constraints.zeta``).
    due_rows
        Add the due-time capacity rows (only tasks with a finite due time count).
    """
    import osqp
    from scipy import sparse

    n, m = ci.num_tasks, ci.num_agvs
    p = np.asarray(p, dtype=float)
    if p.shape != (n, m):
        raise ValueError(f"p: expected shape ({n}, {m}), got {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError("p: entries must be finite and non-negative")
    rows = p.sum(axis=1, keepdims=True)
    p = np.where(rows > 0, p / np.where(rows > 0, rows, 1.0), 1.0 / m)
    zeta = float(ci.instance.constraints.zeta if zeta is None else zeta)
    w, start_leg = estimated_work(ci)
    scale = float(w.mean()) if w.size and w.mean() > 0 else 1.0
    avail = np.asarray(ci.available_at, dtype=float)
    due = np.asarray(ci.due, dtype=float)
    thresholds = np.unique(due[np.isfinite(due)]) if due_rows else np.empty(0)
    nx, nd = n * m, m * len(thresholds)
    nz = nx + m + nd
    # Everything in units of `scale` so that OSQP's tolerances mean the same on every instance.
    ws = w / scale
    price = price_weight * (w + start_leg) / scale

    def xi(j, a):
        return j * m + a

    P = sparse.diags(np.concatenate([np.full(nx, 2.0), np.full(m + nd, 1e-6)]), format="csc")
    q = np.concatenate([(-2.0 * p + price).ravel(), np.full(m + nd, SLACK_PRICE)])
    A_rows, A_cols, A_vals, lo, hi = [], [], [], [], []
    r = 0
    for j in range(n):  # assignment rows
        for a in range(m):
            A_rows.append(r); A_cols.append(xi(j, a)); A_vals.append(1.0)
        lo.append(1.0); hi.append(1.0); r += 1
    for k in range(nz):  # bounds: 0 <= X <= 1, s >= 0
        A_rows.append(r); A_cols.append(k); A_vals.append(1.0)
        lo.append(0.0); hi.append(1.0 if k < nx else np.inf); r += 1
    for a in range(m):  # W_a - zeta/m sum_b W_b - s_a <= 0
        for j in range(n):
            for b in range(m):
                v = (ws[j, b] if b == a else 0.0) - zeta / m * ws[j, b]
                if v != 0.0:
                    A_rows.append(r); A_cols.append(xi(j, b)); A_vals.append(v)
        A_rows.append(r); A_cols.append(nx + a); A_vals.append(-1.0)
        lo.append(-np.inf); hi.append(-(avail[a] - zeta * avail.mean()) / scale); r += 1
    for a in range(m):  # sum_{due_j <= d} w X - s <= d - avail_a
        for t, d in enumerate(thresholds):
            for j in np.flatnonzero(due <= d):
                A_rows.append(r); A_cols.append(xi(int(j), a)); A_vals.append(ws[j, a])
            A_rows.append(r); A_cols.append(nx + m + a * len(thresholds) + t); A_vals.append(-1.0)
            lo.append(-np.inf); hi.append((d - avail[a]) / scale); r += 1
    A = sparse.csc_matrix((A_vals, (A_rows, A_cols)), shape=(r, nz))
    solver = osqp.OSQP()
    solver.setup(P=P, q=q, A=A, l=np.array(lo), u=np.array(hi), verbose=False, eps_abs=1e-6, eps_rel=1e-6,
                 polishing=True, max_iter=20000)
    res = solver.solve(raise_error=False)  # a non-solved status is checked below
    status = str(res.info.status)
    z = res.x
    if status not in ("solved", "solved inaccurate") or z is None or not np.all(np.isfinite(z)):
        raise RuntimeError(f"repair_allocation: OSQP returned no solution (status {status!r})")
    x = np.clip(z[:nx].reshape(n, m), 0.0, 1.0)
    x = x / x.sum(axis=1, keepdims=True)
    alloc = x.argmax(axis=1)
    logger.debug("QP repair on %s: %s, balance slack %.3g, due slack %.3g", ci.instance.name, status,
                 z[nx:nx + m].sum(), z[nx + m:].sum())
    return QpRepair(x=x, allocation=alloc, work=w, workload=avail + (w * x).sum(axis=0),
                    balance_slack=np.maximum(0.0, z[nx:nx + m]) * scale,
                    due_slack=np.maximum(0.0, z[nx + m:]).reshape(m, len(thresholds)) * scale, status=status)


def routes_from_allocation(allocation: np.ndarray, order_key: np.ndarray, m: int) -> tuple[tuple[int, ...], ...]:
    """Routes serving task ``j`` on ``allocation[j]``, each AGV's tasks in increasing ``order_key``."""
    routes: list[list[int]] = [[] for _ in range(m)]
    for j in np.argsort(order_key, kind="stable").tolist():
        routes[int(allocation[j])].append(int(j))
    return tuple(tuple(r) for r in routes)
