"""QP repair of a soft task-to-AGV allocation (OSQP, imported lazily).

Given a soft allocation ``P`` (``n`` tasks x ``m`` AGVs, rows summing to 1,
e.g. how often each task went to each AGV across the policy's rollouts),
:func:`repair_allocation` solves the convex projection

.. math::

    \\min_X \\; \\|X - P\\|_F^2 + \\lambda\\, c \\cdot X
    + \\rho_{bal} \\textstyle\\sum s^{bal} + \\rho_{due} \\sum s^{due}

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
    (slacks priced at ``rho_bal`` and ``rho_due``, :data:`SLACK_PRICE` unless
    the caller weights them), so the QP is always feasible; the returned
    slacks say how far the relaxation had to bend them (0 when it did not).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from hybrid_sched.compiled import CompiledInstance

logger = logging.getLogger(__name__)

MAX_DUE_ROWS = 8
"""Default most due-capacity thresholds per AGV (rows ``m x MAX_DUE_ROWS``)."""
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
    n = ci.num_tasks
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
                      zeta: float | None = None, due_rows: bool = True,
                      slack_prices: tuple[float, float] = (SLACK_PRICE, SLACK_PRICE),
                      max_due_rows: int = MAX_DUE_ROWS, max_iter: int = 4000,
                      time_limit_s: float | None = None) -> QpRepair:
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
    slack_prices
        ``(rho_balance, rho_due)``: the prices of one unit of balance and of due-capacity slack
        (default :data:`SLACK_PRICE` each; the hybrid solver weights them by the checkpoint's
        learned multipliers, :func:`rl.hybrid.multiplier_weights`).
    max_due_rows
        Most due thresholds ``d`` per AGV (the distinct due times, thinned evenly in rank).
    max_iter, time_limit_s
        OSQP's iteration and time limits; an unconverged iterate is still rounded (its status
        says so).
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
    rho_bal, rho_due = (float(v) for v in slack_prices)
    if not (rho_bal >= 0 and rho_due >= 0 and math.isfinite(rho_bal) and math.isfinite(rho_due)):
        raise ValueError(f"slack_prices: must be finite and non-negative, got {slack_prices}")
    thresholds = _due_thresholds(due, max_due_rows) if due_rows else np.empty(0)
    nt = len(thresholds)
    # variables z = [X (n*m, row-major: task j, AGV a), W (m), Wbar (1), s_bal (m), s_due (m*nt)]
    nx, nd = n * m, m * nt
    iw, iwbar, isb, isd = nx, nx + m, nx + m + 1, nx + 2 * m + 1
    nz = isd + nd
    # Everything in units of `scale` so that OSQP's tolerances mean the same on every instance.
    ws = w / scale
    price = price_weight * (w + start_leg) / scale
    P = sparse.diags(np.concatenate([np.full(nx, 2.0), np.full(nz - nx, 1e-6)]), format="csc")
    q = np.concatenate([(-2.0 * p + price).ravel(), np.zeros(m + 1), np.full(m, rho_bal), np.full(nd, rho_due)])
    xj, xa = np.divmod(np.arange(nx), m)  # task and AGV of each X column
    blocks = []  # (rows, cols, vals, lo, hi) per block of constraints
    r0 = 0

    def block(rows, cols, vals, lo, hi):
        nonlocal r0
        blocks.append((np.asarray(rows) + r0, np.asarray(cols), np.asarray(vals, dtype=float),
                       np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)))
        r0 += len(lo)

    # every task on one AGV (in total)
    block(xj, np.arange(nx), np.ones(nx), np.ones(n), np.ones(n))
    # 0 <= X <= 1, slacks >= 0 (W and Wbar are free)
    bounded = np.concatenate([np.arange(nx), np.arange(isb, nz)])
    block(np.arange(bounded.size), bounded, np.ones(bounded.size), np.zeros(bounded.size),
          np.concatenate([np.ones(nx), np.full(nz - isb, np.inf)]))
    # workload: W_a - sum_j ws[j, a] X[j, a] = avail_a
    block(np.concatenate([np.arange(m), xa]), np.concatenate([iw + np.arange(m), np.arange(nx)]),
          np.concatenate([np.ones(m), -ws.ravel()]), avail / scale, avail / scale)
    # mean workload: Wbar - (1/m) sum_a W_a = 0
    block(np.zeros(m + 1, dtype=int), np.concatenate([[iwbar], iw + np.arange(m)]),
          np.concatenate([[1.0], np.full(m, -1.0 / m)]), [0.0], [0.0])
    # zeta-balance: W_a - zeta Wbar - s_a <= 0
    block(np.repeat(np.arange(m), 3),
          np.column_stack([iw + np.arange(m), np.full(m, iwbar), isb + np.arange(m)]).ravel(),
          np.tile([1.0, -zeta, -1.0], m), np.full(m, -np.inf), np.zeros(m))
    if nt:
        # due capacity: sum_{j: due_j <= d_t} ws[j, a] X[j, a] - s_{a,t} <= (d_t - avail_a)
        rows, cols, vals = [], [], []
        for t, d in enumerate(thresholds):
            sel = np.flatnonzero(due[xj] <= d)  # X columns of the tasks due by d
            rows.append(xa[sel] * nt + t)
            cols.append(sel)
            vals.append(ws[xj[sel], xa[sel]])
        rows.append(np.arange(nd))
        cols.append(isd + np.arange(nd))
        vals.append(-np.ones(nd))
        hi = ((thresholds[None, :] - avail[:, None]) / scale).ravel()
        block(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), np.full(nd, -np.inf), hi)
    A = sparse.csc_matrix((np.concatenate([b[2] for b in blocks]),
                           (np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks]))),
                          shape=(r0, nz))
    solver = osqp.OSQP()
    settings = dict(verbose=False, eps_abs=1e-5, eps_rel=1e-5, polishing=True, max_iter=max_iter)
    if time_limit_s is not None:
        settings["time_limit"] = max(1e-3, float(time_limit_s))
    solver.setup(P=P, q=q, A=A, l=np.concatenate([b[3] for b in blocks]), u=np.concatenate([b[4] for b in blocks]),
                 **settings)
    res = solver.solve(raise_error=False)  # a non-solved status is checked below
    status = str(res.info.status)
    z = res.x
    usable = ("solved", "solved inaccurate", "maximum iterations reached", "run time limit reached")
    if status not in usable or z is None or not np.all(np.isfinite(z)):
        raise RuntimeError(f"repair_allocation: OSQP returned no solution (status {status!r})")
    x = np.clip(z[:nx].reshape(n, m), 0.0, 1.0)
    sums = x.sum(axis=1, keepdims=True)
    x = np.where(sums > 0, x / np.where(sums > 0, sums, 1.0), 1.0 / m)
    alloc = x.argmax(axis=1)
    logger.debug("QP repair on %s: %s, balance slack %.3g, due slack %.3g", ci.instance.name, status,
                 z[isb:isd].sum(), z[isd:].sum())
    return QpRepair(x=x, allocation=alloc, work=w, workload=avail + (w * x).sum(axis=0),
                    balance_slack=np.maximum(0.0, z[isb:isd]) * scale,
                    due_slack=np.maximum(0.0, z[isd:]).reshape(m, nt) * scale, status=status)


def _due_thresholds(due: np.ndarray, most: int) -> np.ndarray:
    """The distinct finite due times, thinned to at most ``most`` (evenly spaced in rank, the last kept)."""
    values = np.unique(due[np.isfinite(due)])
    if values.size > most:
        values = values[np.unique(np.linspace(0, values.size - 1, most).round().astype(int))]
    return values


def routes_from_allocation(allocation: np.ndarray, order_key: np.ndarray, m: int) -> tuple[tuple[int, ...], ...]:
    """Routes serving task ``j`` on ``allocation[j]``, each AGV's tasks in increasing ``order_key``."""
    routes: list[list[int]] = [[] for _ in range(m)]
    for j in np.argsort(order_key, kind="stable").tolist():
        routes[int(allocation[j])].append(int(j))
    return tuple(tuple(r) for r in routes)
