"""Fuzzy covariances R1..R4: membership functions, the paper's Tables 1 and 2, fuzzy mean.

Antecedents (all mm, the same five sets TS S M B TB): d_min, sqrt(d_l*d_r) (the product enters
as its geometric mean so the distance sets apply; monotone in the product, same rule meaning),
and min(d_l, d_r). Rule strength AND = min; consequents are singleton covariances; the crisp R is
the fuzzy mean sum(w*c)/sum(w). Unknown inputs (nan) count as far (TB).
"""

from __future__ import annotations

import math
from bisect import bisect_left

from fusion_runtime.fusion.settings import FuzzyConfig

__all__ = ["SETS", "TABLE_1", "TABLE_2", "memberships", "FuzzyCovariances"]

SETS: tuple[str, ...] = ("TS", "S", "M", "B", "TB")

# Table 1 - covariance R1 (corridor). Rows: d_min TS..TB; columns: d_l x d_r TS..TB.
TABLE_1: tuple[tuple[str, ...], ...] = (
    # d_l x d_r:  TS    S     M     B     TB
    ("TB", "TB", "TB", "TB", "TB"),  # d_min TS
    ("S", "M", "B", "TB", "TB"),  # d_min S
    ("TS", "TS", "TS", "TB", "TB"),  # d_min M
    ("TS", "TS", "TS", "TB", "TB"),  # d_min B
    ("TS", "TS", "TS", "TB", "TB"),  # d_min TB
)

# Table 2 - covariances (R2, R3, R4) (goal, avoid, wall). Rows: d_min TS..TB;
# columns: min(d_l, d_r) TS..TB.
TABLE_2: tuple[tuple[tuple[str, str, str], ...], ...] = (
    # min(d_l,d_r): TS                S                  M                  B                  TB
    (("TB", "TS", "TB"), ("TB", "TS", "TB"), ("TB", "TS", "TB"), ("TB", "TS", "TB"), ("TB", "TS", "TB")),  # noqa: E501  TS
    (("TB", "TS", "S"), ("TB", "TS", "M"), ("TB", "TS", "B"), ("TB", "TS", "TB"), ("TB", "TS", "TB")),  # noqa: E501  S
    (("TB", "TB", "TS"), ("TB", "TB", "TS"), ("TB", "TB", "TS"), ("TB", "TB", "TB"), ("TB", "TB", "TB")),  # noqa: E501  M
    (("TB", "TB", "TS"), ("TB", "TB", "TS"), ("B", "TB", "TS"), ("S", "TB", "TB"), ("TS", "TB", "TB")),  # noqa: E501  B
    (("TB", "TB", "TS"), ("TB", "TB", "TS"), ("B", "TB", "TS"), ("S", "TB", "TB"), ("TS", "TB", "TB")),  # noqa: E501  TB
)


def memberships(x: float, breakpoints: tuple[float, ...]) -> tuple[tuple[int, float], ...]:
    """Non-zero memberships of ``x`` (mm) as ``((set_index, degree), ...)``, degrees sum to 1.

    Ruspini partition on breakpoints p0<p1<p2<p3<p4: TS = 1 up to p0 falling to 0 at p1;
    S = p0/p1/p2, M = p1/p2/p3, B = p2/p3/p4 triangles; TB rising from p3 to 1 at p4 and beyond.
    ``nan`` and ``inf`` are TB.
    """
    if x != x:
        return ((4, 1.0),)
    k = bisect_left(breakpoints, x)
    if k == 0:
        return ((0, 1.0),)
    if k >= len(breakpoints):
        return ((len(breakpoints) - 1, 1.0),)
    lo = breakpoints[k - 1]
    up = (x - lo) / (breakpoints[k] - lo)
    if up >= 1.0:
        return ((k, 1.0),)
    return ((k - 1, 1.0 - up), (k, up))


class FuzzyCovariances:
    """Evaluates R1..R4 (dimensionless covariances) from d_min, d_l, d_r (mm)."""

    __slots__ = ("_bp", "_t1", "_t2", "_t3", "_t4")

    def __init__(self, cfg: FuzzyConfig) -> None:
        c = dict(zip(SETS, cfg.singletons, strict=False))
        self._bp = tuple(cfg.breakpoints_mm)
        self._t1 = tuple(tuple(c[cell] for cell in row) for row in TABLE_1)
        self._t2 = tuple(tuple(c[cell[0]] for cell in row) for row in TABLE_2)
        self._t3 = tuple(tuple(c[cell[1]] for cell in row) for row in TABLE_2)
        self._t4 = tuple(tuple(c[cell[2]] for cell in row) for row in TABLE_2)

    def constants(self) -> dict[str, tuple[float, ...]]:
        """The breakpoints (mm) and the four tables' singleton covariances, row by row, as the
        C cycle reads them."""
        out: dict[str, tuple[float, ...]] = {"breakpoints": self._bp}
        for k, table in enumerate((self._t1, self._t2, self._t3, self._t4), start=1):
            out[f"table_{k}"] = tuple(cell for row in table for cell in row)
        return out

    def evaluate(self, d_min: float, d_l: float, d_r: float) -> tuple[float, float, float, float]:
        """Return (R1, R2, R3, R4) for the crisp distances (mm; inf = far, nan = unknown)."""
        bp = self._bp
        m_d = memberships(d_min, bp)
        prod = d_l * d_r
        m_p = memberships(math.sqrt(prod) if prod == prod else prod, bp)
        m_m = memberships(d_l if d_l < d_r or d_r != d_r else d_r, bp)
        t1 = self._t1
        num1 = den1 = 0.0
        for i, a in m_d:
            row = t1[i]
            for j, b in m_p:
                w = a if a < b else b
                num1 += w * row[j]
                den1 += w
        t2, t3, t4 = self._t2, self._t3, self._t4
        n2 = n3 = n4 = den = 0.0
        for i, a in m_d:
            r2, r3, r4 = t2[i], t3[i], t4[i]
            for j, b in m_m:
                w = a if a < b else b
                n2 += w * r2[j]
                n3 += w * r3[j]
                n4 += w * r4[j]
                den += w
        return (num1 / den1, n2 / den, n3 / den, n4 / den)
