"""The pieces both MILP models of the ``mip`` solver share: a sparse row builder, convex
power terms kept as tangent lines, and the test of interchangeable AGVs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

TANGENT_RATIO = 2.0**0.5
TANGENT_RANGE = 2.0**-14
"""Initial tangents of each convex power: at 0 and on a geometric grid (ratio TANGENT_RATIO)
from TANGENT_RANGE times the term's largest possible argument up to it."""


@dataclass
class Rows:
    """A sparse LP under construction: columns with bounds, costs and types; rows as triplets."""

    lower: list[float] = field(default_factory=list)
    upper: list[float] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    integer: list[bool] = field(default_factory=list)
    row_lower: list[float] = field(default_factory=list)
    row_upper: list[float] = field(default_factory=list)
    row_start: list[int] = field(default_factory=lambda: [0])
    row_index: list[int] = field(default_factory=list)
    row_value: list[float] = field(default_factory=list)

    def var(self, lb: float, ub: float, cost: float = 0.0, integer: bool = False) -> int:
        self.lower.append(lb)
        self.upper.append(ub)
        self.cost.append(cost)
        self.integer.append(integer)
        return len(self.lower) - 1

    def binary(self, cost: float = 0.0) -> int:
        return self.var(0.0, 1.0, cost, True)

    def row(self, terms: dict[int, float], lb: float, ub: float) -> None:
        for col, val in terms.items():
            if val != 0.0:
                self.row_index.append(col)
                self.row_value.append(float(val))
        self.row_start.append(len(self.row_index))
        self.row_lower.append(lb)
        self.row_upper.append(ub)


def balance_rows(rows: Rows, balance: str, zeta: float, t_max: int, t_agv: list[int], excess: int | None) -> None:
    """``T_max - zeta * T_avg``: a hard row (``<= 0``), or priced through ``excess >= it`` (soft)."""
    if balance == "off":
        return
    terms = {t_max: 1.0}
    for col in t_agv:
        terms[col] = -zeta / len(t_agv)
    if balance == "hard":
        rows.row(terms, -math.inf, 0.0)
    elif excess is not None:
        terms[excess] = -1.0
        rows.row(terms, -math.inf, 0.0)


def twin_pairs(inst, m: int) -> list[tuple[int, int]]:
    """Each AGV with the next interchangeable one in instance order: the pairs the symmetry rows order."""
    pairs = []
    for a in range(m - 1):
        b = next((b for b in range(a + 1, m) if interchangeable(inst, a, b)), None)
        if b is not None:
            pairs.append((a, b))
    return pairs


def add(terms: dict[int, float], col: int, val: float) -> None:
    terms[col] = terms.get(col, 0.0) + val


def initial_tangents(powers, upper) -> list:
    """Tangent points of every convex power term (``0``, then geometric from ``TANGENT_RANGE * top``).

    Appends the points to each term's ``points`` and returns the ``(term, point)`` cuts.
    """
    cuts = []
    for pw in powers:
        if pw.p != 1.0:
            top = upper[pw.t]
            points = [0.0]
            if top > 0:
                p = top * TANGENT_RANGE
                while p < top:
                    points.append(p)
                    p *= TANGENT_RATIO
                points.append(top)
            for point in points:
                pw.points.append(point)
                cuts.append((pw, point))
    return cuts


@dataclass
class Power:
    """A convex cost ``q >= t^p`` kept as tangent lines: cost column ``q`` of argument column ``t``."""

    t: int
    q: int
    p: float
    points: list[float] = field(default_factory=list)


def interchangeable(inst, a: int, b: int) -> bool:
    """AGVs ``a`` and ``b`` are alike for every figure (same start, speed, availability, range)."""
    x, y = inst.agvs[a], inst.agvs[b]
    return (x.start, x.speed, x.available_at, x.max_distance) == (y.start, y.speed, y.available_at, y.max_distance)
