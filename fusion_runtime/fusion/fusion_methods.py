"""Fusion methods behind one interface: the DIF (default) and four baselines for comparison.

Each fuser takes, per controller in the canonical order (corridor, goal, avoid, wall), the tuple
``(v mm/s, w deg/s, R_v, R_w)`` (R = inf: not active) and returns (v, w); each channel is fused
separately. With no active controller on a channel every method holds its last output (0 at
start). Methods:
* ``dif``      decentralized information filter (``information_filter``), with optional memory.
* ``weighted`` inverse-covariance weights, no memory: sum(z/R)/sum(1/R).
* ``winner``   the lowest R takes all (ties: the first in canonical order).
* ``mean``     equal weights over the active controllers.
* ``priority`` ARIA-resolver style: controllers in ``fusion.priority`` order; controller i's
  strength is s_i = 1/(1 + R_i/r_half) in (0, 1) (0 for R = inf). Walking down the order with
  budget b = 1, each takes a_i = min(s_i, b), b -= a_i, until b = 0; output sum(a_i z_i)/sum(a_i).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

from fusion_runtime.fusion.information_filter import DecentralizedInformationFilter
from fusion_runtime.fusion.settings import CONTROLLER_NAMES, CoreSettings

__all__ = [
    "Fuser",
    "WeightedFuser",
    "WinnerFuser",
    "MeanFuser",
    "PriorityFuser",
    "make_fuser",
]

Outputs = Sequence[tuple[float, float, float, float]]
_INF = math.inf


class Fuser(Protocol):
    """Fuses controller outputs into one (v, w)."""

    def fuse(self, outputs: Outputs) -> tuple[float, float]:
        """``outputs``: (v, w, R_v, R_w) per controller, canonical order."""
        ...

    def reset(self) -> None:
        """Forget any state."""
        ...


class _Held:
    """Common 'hold the last value when nothing is active' state."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last = [0.0, 0.0]

    def reset(self) -> None:
        self._last = [0.0, 0.0]

    def _channel(self, outputs: Outputs, k: int) -> float:
        raise NotImplementedError

    def fuse(self, outputs: Outputs) -> tuple[float, float]:
        for k in (0, 1):
            r = self._channel(outputs, k)
            if r == r:  # nan = nothing active on this channel
                self._last[k] = r
        return self._last[0], self._last[1]


class WeightedFuser(_Held):
    """Inverse-covariance weighted mean without memory."""

    __slots__ = ()

    def _channel(self, outputs: Outputs, k: int) -> float:
        num = den = 0.0
        for o in outputs:
            r = o[2 + k]
            if r != _INF:
                num += o[k] / r
                den += 1.0 / r
        return num / den if den > 0.0 else math.nan


class WinnerFuser(_Held):
    """Lowest covariance takes all."""

    __slots__ = ()

    def _channel(self, outputs: Outputs, k: int) -> float:
        best_r = _INF
        best = math.nan
        for o in outputs:
            if o[2 + k] < best_r:
                best_r = o[2 + k]
                best = o[k]
        return best


class MeanFuser(_Held):
    """Equal weights over active controllers."""

    __slots__ = ()

    def _channel(self, outputs: Outputs, k: int) -> float:
        # a plain running sum, left to right (sum() of floats is compensated from Python 3.12)
        total = 0.0
        n = 0
        for o in outputs:
            if o[2 + k] != _INF:
                total += o[k]
                n += 1
        return total / n if n else math.nan


class PriorityFuser(_Held):
    """Priority resolver with strengths from the covariances (see module docstring)."""

    __slots__ = ("_order", "_r_half")

    def __init__(self, order: Sequence[int], r_half: float) -> None:
        super().__init__()
        self._order = tuple(order)
        self._r_half = r_half

    def _channel(self, outputs: Outputs, k: int) -> float:
        budget = 1.0
        num = den = 0.0
        for idx in self._order:
            o = outputs[idx]
            r = o[2 + k]
            if r == _INF:
                continue
            a = min(1.0 / (1.0 + r / self._r_half), budget)
            num += a * o[k]
            den += a
            budget -= a
            if budget <= 0.0:
                break
        return num / den if den > 0.0 else math.nan


def make_fuser(cfg: CoreSettings) -> Fuser:
    """Build the fuser named by ``cfg.fusion.method``."""
    method = cfg.fusion.method
    factories: dict[str, Callable[[], Fuser]] = {
        "dif": lambda: DecentralizedInformationFilter(cfg.dif),
        "weighted": WeightedFuser,
        "winner": WinnerFuser,
        "mean": MeanFuser,
        "priority": lambda: PriorityFuser(
            [CONTROLLER_NAMES.index(n) for n in cfg.fusion.priority], cfg.fusion.priority_r_half
        ),
    }
    return factories[method]()
