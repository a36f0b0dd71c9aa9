"""Decentralized information filter (DIF): one scalar channel for v and one for w.

Theory of operation, per channel (scalar information form, Y = 1/P, y = Y*x):
  state model      x_k = x_{k-1} + noise(Q)            (random walk)
  prediction       Y- = (1/Y + Q)^-1,  y- = Y-*x       (Y = 0 stays 0: no information)
  local filter i   z_i = controller output, R_i from the fuzzy block:
                   i_i = z_i/R_i,  I_i = 1/R_i          (R_i = inf contributes 0, 0)
  global filter    Y+ = Y- + sum I_i,  y+ = y- + sum i_i,  x^ = y+/Y+
Without memory Y- = y- = 0 every cycle, so x^ is exactly the inverse-variance mean of the active
outputs. When no controller contributes and there is no prior information (Y+ = 0), the filter
holds its last estimate (0 before the first contribution); with memory it holds x^ as well
while its information decays by the prediction (Q grows the covariance every cycle).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from fusion_runtime.fusion.settings import DifConfig

__all__ = [
    "predict",
    "local_information",
    "update",
    "InformationFilter",
    "DecentralizedInformationFilter",
]


def predict(Y: float, y: float, Q: float) -> tuple[float, float]:  # noqa: N803 - textbook names
    """Random-walk prediction in information form: returns (Y-, y-)."""
    if Y <= 0.0:
        return 0.0, 0.0
    Yp = 1.0 / (1.0 / Y + Q)  # noqa: N806
    return Yp, Yp * (y / Y)


def local_information(z: float, R: float) -> tuple[float, float]:  # noqa: N803
    """Local filter contribution (i, I) = (z/R, 1/R); (0, 0) for R = inf."""
    if R == math.inf:
        return 0.0, 0.0
    return z / R, 1.0 / R


def update(
    Y: float, y: float, contributions: Iterable[tuple[float, float]]  # noqa: N803
) -> tuple[float, float]:
    """Global filter: Y+ = Y- + sum I_i, y+ = y- + sum i_i; ``contributions`` are (i, I)."""
    for i, info in contributions:
        y += i
        Y += info
    return Y, y


class InformationFilter:
    """One channel of the DIF holding (Y, y) and the last estimate."""

    __slots__ = ("Q", "memory", "Y", "y", "x")

    def __init__(self, Q: float, memory: bool = True) -> None:  # noqa: N803
        if not Q > 0.0:
            raise ValueError(f"process noise Q must be > 0, got {Q}")
        self.Q = Q
        self.memory = memory
        self.Y = 0.0
        self.y = 0.0
        self.x = 0.0

    def reset(self) -> None:
        """Forget all information and the held estimate."""
        self.Y = self.y = self.x = 0.0

    def step(self, z: Sequence[float], R: Sequence[float]) -> float:  # noqa: N803
        """Predict, fuse the outputs ``z`` with covariances ``R`` (inf = absent); return x^."""
        if self.memory:
            Y, y = predict(self.Y, self.y, self.Q)  # noqa: N806
        else:
            Y, y = 0.0, 0.0  # noqa: N806
        for zi, ri in zip(z, R, strict=False):
            if ri != math.inf:
                y += zi / ri
                Y += 1.0 / ri  # noqa: N806
        if Y > 0.0:
            self.x = y / Y
        self.Y, self.y = Y, y
        return self.x


class DecentralizedInformationFilter:
    """The two DIFs (v in mm/s, w in deg/s) behind the ``Fuser`` interface."""

    __slots__ = ("v", "w")

    def __init__(self, cfg: DifConfig) -> None:
        self.v = InformationFilter(cfg.q_v, cfg.memory)
        self.w = InformationFilter(cfg.q_w, cfg.memory)

    def reset(self) -> None:
        """Reset both channels."""
        self.v.reset()
        self.w.reset()

    def fuse(self, outputs: Sequence[tuple[float, float, float, float]]) -> tuple[float, float]:
        """Fuse ``(v, w, R_v, R_w)`` per controller into (v mm/s, w deg/s)."""
        return (
            self.v.step([o[0] for o in outputs], [o[2] for o in outputs]),
            self.w.step([o[1] for o in outputs], [o[3] for o in outputs]),
        )
