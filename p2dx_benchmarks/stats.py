"""Robust summaries of repeated timings: median, p5/p95, IQR, and the figure type the
benchmarks print (value in a stated unit with its spread)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Figure", "percentile", "summarize", "ratio"]


def percentile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated ``q``-th percentile (0..100) of ``values``; nan when empty."""
    if not values:
        return math.nan
    data = sorted(values)
    if len(data) == 1:
        return float(data[0])
    pos = (len(data) - 1) * min(max(q, 0.0), 100.0) / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    frac = pos - lo
    return float(data[lo] + (data[hi] - data[lo]) * frac)


@dataclass(frozen=True, slots=True)
class Figure:
    """One measured figure: median and spread of ``n`` samples, in ``unit``."""

    median: float
    p5: float
    p95: float
    q1: float
    q3: float
    n: int
    unit: str

    def as_dict(self) -> dict[str, float | int | str]:
        """JSON-ready mapping of every field."""
        return {
            "median": self.median, "p5": self.p5, "p95": self.p95,
            "q1": self.q1, "q3": self.q3, "n": self.n, "unit": self.unit,
        }

    def text(self, fmt: str = ".3g") -> str:
        """``median [p5..p95] unit`` for the readable table."""
        return (f"{format(self.median, fmt)} [{format(self.p5, fmt)}..{format(self.p95, fmt)}]"
                f" {self.unit}")


def summarize(values: Sequence[float], unit: str) -> Figure:
    """Median, p5, p95 and quartiles of ``values`` (same unit as the samples)."""
    return Figure(
        median=percentile(values, 50.0),
        p5=percentile(values, 5.0),
        p95=percentile(values, 95.0),
        q1=percentile(values, 25.0),
        q3=percentile(values, 75.0),
        n=len(values),
        unit=unit,
    )


def ratio(numerators: Sequence[float], denominators: Sequence[float]) -> Figure:
    """Per-round ratios num[i]/den[i] (rounds measured side by side) summarised."""
    values = [a / b for a, b in zip(numerators, denominators, strict=False) if b > 0]
    return summarize(values, "x")
