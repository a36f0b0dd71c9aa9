"""Robot parameters per subtype (ARCOS.md 4.7, 6.1, 6.2): conversion factors, geometry,
limits, sonar poses, and the unit conversions between mm / deg and raw protocol values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any

from .errors import UnknownRobotType

__all__ = [
    "ANGLE_CONV_EXACT",
    "ROBOT_PARAMS",
    "RobotParams",
    "SonarPose",
    "encode_heading",
    "encode_position",
    "mm_to_pos_units",
    "params_for",
    "pos_units_to_mm",
    "range_to_raw",
    "raw_to_range_mm",
    "rotvel_to_raw",
    "vel2_to_mm_s",
    "vel_to_raw",
]

# ARIA's built-in AngleConvFactor is the literal 0.001534 and p2dx.p says 0.00153; both
# approximate 2*pi/4096, which is what we encode and decode with.
ANGLE_CONV_EXACT = 2.0 * math.pi / 4096.0
UNITS_PER_REV = 4096


@dataclass(frozen=True, slots=True)
class SonarPose:
    """A sonar disc on the robot: x mm forward, y mm left, heading deg CCW from forward."""

    x_mm: float
    y_mm: float
    th_deg: float


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Per-type constants. Conversions multiply a raw value to get mm, rad, mm/s or mm;
    ``diff_conv`` turns (right - left)/2 mm/s into rad/s; ``vel2_divisor`` is mm/s per
    VEL2 byte unit."""

    subtype: str
    dist_conv: float
    angle_conv_rad: float
    vel_conv: float
    range_conv: float
    diff_conv: float
    vel2_divisor: float
    radius_mm: float
    width_mm: float
    length_mm: float
    length_front_mm: float
    length_rear_mm: float
    max_vel_mm_s: float
    max_rvel_deg_s: float
    trans_accel_mm_s2: float = 1000.0
    rot_accel_deg_s2: float = 100.0
    sonar_max_range_mm: float = 5000.0
    sonar_min_range_mm: float = 100.0
    sonar_poses: tuple[SonarPose, ...] = ()

    def __post_init__(self) -> None:
        for name in ("dist_conv", "angle_conv_rad", "vel_conv", "range_conv", "diff_conv",
                     "vel2_divisor"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"robot parameter {name} must be > 0, got {getattr(self, name)}")


_ARIA_SONAR = tuple(
    SonarPose(x, y, th)
    for x, y, th in (
        (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
        (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
        (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
        (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
    )
)


def _dx(subtype: str, dist_conv: float, range_conv: float) -> RobotParams:
    # Geometry, limits and sonar table are ARIA's p2dx.p (p3dx.p carries the same values;
    # the reference gives no separate geometry for p3dx-sh / p2de, so they share it).
    return RobotParams(
        subtype=subtype, dist_conv=dist_conv, angle_conv_rad=ANGLE_CONV_EXACT, vel_conv=1.0,
        range_conv=range_conv, diff_conv=0.0056, vel2_divisor=20.0, radius_mm=250.0,
        width_mm=425.0, length_mm=511.0, length_front_mm=210.0, length_rear_mm=301.0,
        max_vel_mm_s=2200.0, max_rvel_deg_s=500.0, sonar_poses=_ARIA_SONAR,
    )


ROBOT_PARAMS: Mapping[str, RobotParams] = MappingProxyType(
    {
        "p2dx": _dx("p2dx", 0.84, 0.268),
        "p3dx": _dx("p3dx", 0.485, 1.0),
        "p3dx-sh": _dx("p3dx-sh", 1.0, 1.0),
        "p2de": _dx("p2de", 0.969, 0.268),
    }
)

_OVERRIDABLE = frozenset(
    f.name for f in fields(RobotParams) if f.name not in ("subtype", "sonar_poses")
)


def params_for(subtype: str, overrides: Mapping[str, float] | None = None) -> RobotParams:
    """Parameters for ``subtype`` (case-insensitive, e.g. "P2DX"), with numeric fields
    replaced by ``overrides``.

    Raises:
        UnknownRobotType: no table for ``subtype`` (message names it and the known ones).
        ValueError: an override names no numeric field, or makes a factor <= 0.
    """
    base = ROBOT_PARAMS.get(subtype.strip().lower())
    if base is None:
        raise UnknownRobotType(
            f"unknown robot subtype {subtype!r}; known: {', '.join(sorted(ROBOT_PARAMS))}"
        )
    if not overrides:
        return base
    for name in overrides:
        if name not in _OVERRIDABLE:
            raise ValueError(
                f"unknown robot parameter {name!r}; overridable: {', '.join(sorted(_OVERRIDABLE))}"
            )
    changes: dict[str, Any] = {k: float(v) for k, v in overrides.items()}
    return replace(base, **changes)


def _clamp(value: int, lo: int, hi: int) -> int:
    return max(lo, min(value, hi))


def mm_to_pos_units(mm: float, params: RobotParams) -> int:
    """Distance in mm -> nearest whole number of position units (unwrapped)."""
    return round(mm / params.dist_conv)


def pos_units_to_mm(units: int, params: RobotParams) -> float:
    """Position units -> mm."""
    return units * params.dist_conv


def encode_position(mm: float, params: RobotParams) -> int:
    """Odometry coordinate in mm -> XPOS/YPOS field value (16-bit wrap, 0..65535)."""
    return mm_to_pos_units(mm, params) & 0xFFFF


def encode_heading(th_rad: float, params: RobotParams) -> int:
    """Heading in rad (CCW) -> THPOS field value 0..4095."""
    return round(th_rad / params.angle_conv_rad) % UNITS_PER_REV


def range_to_raw(mm: float, params: RobotParams) -> int:
    """Sonar range in mm -> raw sonar units, rounded and clamped to 0..65535."""
    return _clamp(round(mm / params.range_conv), 0, 0xFFFF)


def raw_to_range_mm(raw: int, params: RobotParams) -> float:
    """Raw sonar units -> mm."""
    return raw * params.range_conv


def vel_to_raw(mm_s: float, params: RobotParams) -> int:
    """Wheel speed mm/s -> LVEL/RVEL field value, clamped to int16."""
    return _clamp(round(mm_s / params.vel_conv), -0x8000, 0x7FFF)


def rotvel_to_raw(deg_s: float) -> int:
    """Rotational velocity deg/s -> ROTVEL field value (0.1 deg/s), clamped to int16."""
    return _clamp(round(deg_s * 10.0), -0x8000, 0x7FFF)


def vel2_to_mm_s(high: int, low: int, params: RobotParams) -> tuple[float, float]:
    """VEL2 (high, low) unsigned bytes -> (left, right) mm/s: signed byte x vel2_divisor."""
    left = high - 0x100 if high & 0x80 else high
    right = low - 0x100 if low & 0x80 else low
    return left * params.vel2_divisor, right * params.vel2_divisor
