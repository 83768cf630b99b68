"""Integer data of the CP-SAT circuit model: ticks, rounding errors, integer coefficients.

The *data* section of :mod:`solvers.cpsat_circuit` (see its docstring, "Rounding and
what the statuses mean"): every duration and length of a compiled instance rounded to
integer ticks at a stated resolution, with the worst rounding error of any route, and the
objective's real coefficients turned into integers with their relative error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hybrid_sched.compiled import CompiledInstance

MAX_TIME_TICKS = 10**9
"""Largest horizon in ticks when every term is linear in the times."""

MAX_PRODUCT = 10**12
"""Largest value of a power term ``v^p`` in ticks (so that its integer coefficient keeps precision)."""

MAX_OBJECTIVE_ACTIVITY = 2**60
"""Upper bound on the integer objective's activity, which fixes the coefficient scale ``Q``."""


@dataclass
class Scaled:
    """Integer data of the model and the rounding errors (real units)."""

    time_scale: int
    distance_scale: int
    empty: np.ndarray  # (m, n + 1, n) ticks: from start (row 0) or delivery of task i-1 to pickup of j
    proc: np.ndarray  # (m, n) ticks
    ret: np.ndarray  # (m, n) ticks: delivery of j back to the AGV's start
    release: np.ndarray  # (n,) ticks
    avail: np.ndarray  # (m,) ticks
    d_empty: np.ndarray  # (m, n + 1, n) distance ticks
    d_loaded: np.ndarray  # (n,) distance ticks
    d_ret: np.ndarray  # (m, n) distance ticks
    horizon: int  # ticks
    delta_t: float
    delta_d: float


def _pow10scale(horizon: float, limit: int) -> int:
    """Largest ``10**p`` (p >= 0) with ``horizon * 10**p <= limit``."""
    if horizon <= 0:
        return 1
    p = math.floor(math.log10(limit / horizon))
    return 10 ** max(0, p)


def _exactscale(values: list[np.ndarray], limit: int) -> int | None:
    """Smallest ``10**p <= limit`` at which every value is an integer (to float noise), or None."""
    flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])
    flat = flat[np.isfinite(flat)]
    scale = 1
    while scale <= limit:
        xs = flat * scale
        if np.all(np.abs(xs - np.rint(xs)) <= 1e-9 * np.maximum(1.0, np.abs(xs))):
            return scale
        scale *= 10
    return None


def _round(x: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer ticks and the absolute rounding error in real units."""
    xs = np.rint(np.asarray(x, dtype=float) * scale)
    return xs.astype(np.int64), np.abs(xs / scale - x)


def scale(ci: CompiledInstance, power_caps: list[tuple[str, float | None, float, int]]) -> Scaled:
    """Round every duration and length of ``ci`` to ticks.

    ``power_caps``: for every power term ``v^p`` (p >= 2), ``(kind, cap, p, mult)`` with kind
    ``time`` or ``distance``, ``cap`` the largest value of ``v`` in real units (None: the
    horizon) and ``v`` counted in units of ``1 / (scale * mult)``; the scale keeps every
    ``(cap * scale * mult)^p`` below :data:`MAX_PRODUCT`.
    """
    inst = ci.instance
    n, m = ci.num_tasks, ci.num_agvs
    speed = ci.speed
    origin = np.empty((m, n + 1), dtype=np.int64)  # key node of each predecessor, per AGV
    for a in range(m):
        origin[a, 0] = ci.agv_start[a]
        origin[a, 1:] = ci.delivery
    lengths = ci.dist[origin[:, :, None], ci.pickup[None, None, :]]  # (m, n+1, n)
    ret_len = ci.dist[ci.delivery[None, :], ci.agv_start[:, None]]  # (m, n)
    proc = ci.pickup_service[None, :] + ci.loaded_dist[None, :] / speed[:, None] + ci.delivery_service[None, :]
    empty = lengths / speed[:, None, None]
    ret = ret_len / speed[:, None]
    back = ret.max(axis=1) if inst.constraints.return_to_start else np.zeros(m)
    horizon = (max(ci.available_at.max(), ci.release.max())
               + float((empty.max(axis=(0, 1)) + proc.max(axis=0)).sum()) + float(back.max()))
    t_limit = _pow10scale(horizon, MAX_TIME_TICKS)
    for kind, cap, p, mult in power_caps:
        if kind == "time":
            t_limit = min(t_limit, _pow10scale((horizon if cap is None else cap) * mult, int(MAX_PRODUCT ** (1 / p))))
    ts = _exactscale([empty, proc, ret, ci.release, ci.available_at, ci.due], t_limit) or t_limit
    e_t, e_err = _round(empty, ts)
    p_t, p_err = _round(proc, ts)
    r_t, r_err = _round(ret, ts)
    rel_t, rel_err = _round(ci.release, ts)
    av_t, av_err = _round(ci.available_at, ts)
    delta_t = max(float(rel_err.max()), float(av_err.max())) + float((e_err.max(axis=(0, 1)) + p_err.max(axis=0)).sum())
    if inst.constraints.return_to_start:
        delta_t += float(r_err.max())
    d_total = float(lengths.max(axis=(0, 1)).sum() + ci.loaded_dist.sum() + m * ret_len.max())
    d_limit = _pow10scale(d_total, MAX_TIME_TICKS)
    for kind, cap, p, mult in power_caps:
        if kind == "distance":
            d_limit = min(d_limit, _pow10scale((d_total if cap is None else cap) * mult, int(MAX_PRODUCT ** (1 / p))))
    ds = _exactscale([lengths, ci.loaded_dist, ret_len, ci.max_distance], d_limit) or d_limit
    de_t, de_err = _round(lengths, ds)
    dl_t, dl_err = _round(ci.loaded_dist, ds)
    dr_t, dr_err = _round(ret_len, ds)
    delta_d = float(de_err.max(axis=(0, 1)).sum() + dl_err.sum())
    if inst.constraints.return_to_start:
        delta_d += m * float(dr_err.max())
    horizon_t = int(max(av_t.max(), rel_t.max()) + (e_t.max(axis=(0, 1)) + p_t.max(axis=0)).sum()
                    + (r_t.max() if inst.constraints.return_to_start else 0)) + 1
    return Scaled(ts, ds, e_t, p_t, r_t, rel_t, av_t, de_t, dl_t, dr_t, horizon_t, delta_t, delta_d)


def frac(x: float) -> Fraction:
    """The shortest decimal that reads back as ``x``, as a fraction (data are written in decimal)."""
    return Fraction(repr(float(x)))


def integer_coefficients(terms: list[tuple]) -> tuple[float, list[int], float]:
    """Scale ``Q``, integer coefficients and their largest relative error for the objective terms."""
    if not terms:
        return 1.0, [], 0.0
    fracs = [t[4] for t in terms]
    if all(f is not None for f in fracs):
        q = 1
        for f in fracs:
            q = q * f.denominator // math.gcd(q, f.denominator)
        ints = [int(f * q) for f in fracs]
        if sum(i * t[2] for i, t in zip(ints, terms)) <= MAX_OBJECTIVE_ACTIVITY and all(i > 0 for i in ints):
            # exact but for the decimal-vs-binary difference of the float data (one ulp)
            return float(q), ints, 1e-15
    activity = sum(t[0] * t[2] for t in terms)
    q = MAX_OBJECTIVE_ACTIVITY / activity if activity > 0 else 1.0
    ints = [max(1, round(t[0] * q)) for t in terms]
    err = max(abs(i / (t[0] * q) - 1) for i, t in zip(ints, terms))
    return q, ints, err


def is_int(x: float) -> bool:
    return float(x).is_integer()


def power_increase(value_cap: float, delta: float, power: float) -> float:
    """``(v + delta)^p - v^p`` at the largest ``v``: the worst change of a convex power term."""
    return (value_cap + delta) ** power - value_cap**power
