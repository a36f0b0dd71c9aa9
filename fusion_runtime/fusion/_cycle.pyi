"""Types of the C control cycle (fusion_runtime/fusion/_cycle.c)."""

from collections.abc import Sequence
from typing import Any

import numpy as np

from fusion_runtime.records import CycleRecord

class Engine:
    def __init__(self, params: dict[str, Any], record_cls: type[Any], output_cls: type[Any],
                 names: Sequence[str]) -> None: ...
    def step(self, cycle: int, t: float, x: float, y: float, th: float, v: float, w: float,
             ranges: np.ndarray | Sequence[float], goal_x: float, goal_y: float,
             waypoint: int, /) -> CycleRecord: ...
    def reset(self) -> None: ...
    def new_phase(self) -> None: ...

def hypot(a: float, b: float, /) -> float: ...
