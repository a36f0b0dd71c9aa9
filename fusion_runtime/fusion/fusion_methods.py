"""Fusion methods behind one interface: the DIF (default) and four baselines for comparison.

Each fuser takes, per controller in the configured order (default corridor, goal, avoid, wall),
the tuple ``(v mm/s, w deg/s, R_v, R_w)`` (R = inf: not active) and returns (v, w); each channel
is fused separately. ``fusion.method`` names a built-in below or a ``FuserFactory`` elsewhere
(``module:Class`` or an entry point of ``p2dx_fusion.fusion_methods``, docs/extending.md).
With no active controller on a channel every method holds its last output (0 at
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
from fusion_runtime.fusion.plugin_spec import METHOD_GROUP, load_spec
from fusion_runtime.fusion.settings import METHOD_NAMES, CoreSettings, priority_order

__all__ = [
    "Fuser",
    "FuserFactory",
    "Outputs",
    "WeightedFuser",
    "WinnerFuser",
    "MeanFuser",
    "PriorityFuser",
    "make_fuser",
]

Outputs = Sequence[tuple[float, float, float, float]]
_INF = math.inf


class Fuser(Protocol):
    """A fusion method: the controllers' commands of one cycle in, one (v, w) out.

    ``fuse(outputs)``: ``outputs`` holds, per configured controller in configured order,
    ``(v mm/s, w deg/s, R_v, R_w)``: the command and its covariance per channel
    (dimensionless, > 0; ``inf`` = not active this cycle: out of context or eliminated).
    Returns (v mm/s, w deg/s); the core clips them to the controllers' bounds afterwards. With
    nothing active on a channel the built-ins hold their last output (0 at start).

    ``reset()``: forget any state (a new mission, a recovery).
    """

    def fuse(self, outputs: Outputs) -> tuple[float, float]:
        """(v mm/s, w deg/s) from (v, w, R_v, R_w) per controller, configured order."""
        ...

    def reset(self) -> None:
        """Forget any state."""
        ...


class FuserFactory(Protocol):
    """What ``fusion.method = "module:Class"`` names: called once per core with the core's
    settings (every section, read-only) and the configured controllers' names, in the order
    ``fuse`` gets their outputs."""

    def __call__(self, cfg: CoreSettings, names: tuple[str, ...]) -> Fuser: ...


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


def make_fuser(cfg: CoreSettings, names: tuple[str, ...] | None = None) -> Fuser:
    """Build the fuser named by ``cfg.fusion.method`` for the controllers ``names`` (default:
    ``cfg.fusion.controller_names``). Raises PluginError for a method that names nothing."""
    method = cfg.fusion.method
    names = cfg.fusion.controller_names if names is None else names
    factories: dict[str, Callable[[], Fuser]] = {
        "dif": lambda: DecentralizedInformationFilter(cfg.dif),
        "weighted": WeightedFuser,
        "winner": WinnerFuser,
        "mean": MeanFuser,
        "priority": lambda: PriorityFuser(
            priority_order(cfg.fusion.priority, names), cfg.fusion.priority_r_half
        ),
    }
    if method in factories:
        return factories[method]()
    factory = load_spec(method, METHOD_GROUP, METHOD_NAMES)
    if not callable(factory):
        raise TypeError(f"fusion.method {method!r} is not a fusion method class")
    fuser: Fuser = factory(cfg, names)
    return fuser
