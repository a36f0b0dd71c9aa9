"""Tunables of the paper's fusion core: perception, fuzzy sets, controllers, DIF, supervisor.

Pure pydantic models with their defaults; units are in the field names (mm, mm/s, deg/s, s).
The runtime's whole configuration (``fusion_runtime.config.Config``) holds these as sections;
the core only needs an object with those sections, described by ``CoreSettings``.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Protocol

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from fusion_runtime.fusion.plugin_spec import CONTROLLER_GROUP, METHOD_GROUP, PluginError, load_spec

__all__ = [
    "CONTROLLER_NAMES",
    "METHOD_NAMES",
    "controller_name",
    "priority_order",
    "CoreSettings",
    "Section",
    "FusionConfig",
    "InverseDynamicsConfig",
    "PerceptionConfig",
    "FuzzyConfig",
    "CorridorConfig",
    "GoalConfig",
    "AvoidConfig",
    "WallConfig",
    "ControllersConfig",
    "DifConfig",
    "SupervisorConfig",
]

#: Canonical controller order everywhere (R1..R4 of the paper).
CONTROLLER_NAMES: tuple[str, str, str, str] = ("corridor", "goal", "avoid", "wall")
#: The built-in fusion methods (docs/fusion.md).
METHOD_NAMES: tuple[str, ...] = ("dif", "weighted", "winner", "mean", "priority")


class Section(BaseModel):
    """A frozen configuration section that rejects unknown keys."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _strictly_increasing(values: tuple[float, ...], what: str) -> tuple[float, ...]:
    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{what} must be strictly increasing, got {list(values)}")
    return values


def _discs(values: tuple[int, ...]) -> tuple[int, ...]:
    if any(d < 0 or d > 31 for d in values):
        raise ValueError(f"sonar disc numbers must be in 0..31, got {list(values)}")
    if len(set(values)) != len(values):
        raise ValueError(f"sonar disc numbers must be unique, got {list(values)}")
    return values


def controller_name(spec: str) -> str:
    """The name a configured controller's records carry: the built-in name, or the ``name``
    attribute of the class ``spec`` names. Raises PluginError for a spec that names nothing
    usable as a controller."""
    obj = load_spec(spec, CONTROLLER_GROUP, CONTROLLER_NAMES)
    if obj is None:
        return spec
    name = getattr(obj, "name", None)
    if not callable(obj) or not isinstance(name, str) or not name:
        raise PluginError(f"{spec!r} is not a controller class (it needs a str attribute 'name' "
                          "and to be called with the controllers section)")
    missing = [m for m in ("command", "covariance") if not callable(getattr(obj, m, None))]
    if missing:
        raise PluginError(f"{spec!r} is not a controller: no {' and no '.join(missing)} method")
    return name


def _controller_spec(spec: str) -> str:
    controller_name(spec)
    return spec


def _method_spec(spec: str) -> str:
    obj = load_spec(spec, METHOD_GROUP, METHOD_NAMES)
    if obj is not None and not callable(obj):
        raise PluginError(f"{spec!r} is not a fusion method class")
    return spec


def priority_order(priority: tuple[str, ...], names: tuple[str, ...]) -> tuple[int, ...]:
    """Indices into ``names`` (the configured controllers' names) in priority order: those
    ``priority`` lists first, in its order, then the others in configured order."""
    listed = [names.index(n) for n in priority if n in names]
    return tuple(listed + [k for k in range(len(names)) if k not in listed])


class FusionConfig(Section):
    """Which controllers, in which order; which fusion method; the priority order and strength
    scale of the ``priority`` method.

    ``controllers`` and ``method`` take a built-in name, ``"module:Class"`` or the name of an
    entry point (groups ``p2dx_fusion.controllers`` / ``p2dx_fusion.fusion_methods``); they are
    imported when the configuration is validated (docs/extending.md).
    """

    controllers: tuple[Annotated[str, AfterValidator(_controller_spec)], ...] = Field(
        CONTROLLER_NAMES, min_length=1)
    method: Annotated[str, AfterValidator(_method_spec)] = "dif"
    priority: tuple[str, ...] = ("avoid", "wall", "corridor", "goal")
    priority_r_half: float = Field(1.0, gt=0)  # R at which a controller's strength is 1/2

    @property
    def controller_names(self) -> tuple[str, ...]:
        """The configured controllers' names, in configured order."""
        return tuple(controller_name(s) for s in self.controllers)

    @field_validator("controllers")
    @classmethod
    def _unique(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        names = [controller_name(s) for s in v]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"two controllers named {twice}")
        return v

    @field_validator("priority")
    @classmethod
    def _is_permutation(cls, v: tuple[str, ...], info: ValidationInfo) -> tuple[str, ...]:
        specs = info.data.get("controllers", CONTROLLER_NAMES)  # absent: it failed already
        names = [controller_name(s) for s in specs]
        if len(set(v)) != len(v) or not set(v) <= set(names) | set(CONTROLLER_NAMES):
            raise ValueError(f"must be a permutation of {names} or of part of it (built-in "
                             f"names not configured are skipped), got {list(v)}")
        return v


class InverseDynamicsConfig(Section):
    """Eq. (3)-(5): model w/w_r = k/(s^2+as+b) (1/s^2, 1/s, 1/s^2) and error gains kp, kd."""

    enabled: bool = False
    k: float = Field(16.0, gt=0)
    a: float = Field(8.0, gt=0)
    b: float = Field(16.0, gt=0)
    kp: float = Field(16.0, gt=0)
    kd: float = Field(8.0, gt=0)


class PerceptionConfig(Section):
    """Which sonar discs feed which variable (0-based disc numbers, p2dx layout)."""

    d_min_discs: tuple[int, ...] = Field((2, 3, 4, 5), min_length=1)
    obstacle_discs: tuple[int, ...] = Field((1, 2, 3, 4, 5, 6), min_length=1)
    left_discs: tuple[int, ...] = Field((0, 15), min_length=1)
    right_discs: tuple[int, ...] = Field((7, 8), min_length=1)
    left_wall_pair: tuple[int, int] = (0, 15)  # (front disc, rear disc)
    right_wall_pair: tuple[int, int] = (7, 8)
    max_range_mm: float = Field(5000.0, gt=0)  # readings at or beyond are "no echo"
    wall_max_dist_mm: float = Field(2000.0, gt=0)  # from the robot centre
    corridor_max_width_mm: float = Field(3000.0, gt=0)
    corridor_max_angle_diff_deg: float = Field(20.0, gt=0, le=90)
    wall_max_angle_deg: float = Field(35.0, gt=0, le=90)  # steeper pair lines are not walls

    @field_validator(
        "d_min_discs", "obstacle_discs", "left_discs", "right_discs",
        "left_wall_pair", "right_wall_pair",
    )
    @classmethod
    def _check_discs(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        return _discs(v)


class FuzzyConfig(Section):
    """Ruspini partition breakpoints (mm) and singleton covariances for TS, S, M, B, TB."""

    breakpoints_mm: tuple[float, float, float, float, float] = (500.0, 900.0, 1500.0, 2500.0, 4000.0)
    singletons: tuple[float, float, float, float, float] = (0.01, 0.1, 1.0, 10.0, 100.0)

    @field_validator("breakpoints_mm")
    @classmethod
    def _bp(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if v[0] <= 0 or not all(math.isfinite(x) for x in v):
            raise ValueError("breakpoints must be finite and > 0")
        return _strictly_increasing(v, "breakpoints_mm")

    @field_validator("singletons")
    @classmethod
    def _sg(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not (x > 0 and math.isfinite(x)) for x in v):
            raise ValueError("singleton covariances must be finite and > 0")
        return _strictly_increasing(v, "singletons")


class CorridorConfig(Section):
    """R1: centring law w = k_psi*sin(psi) + v*q/e0^2 (1/s, mm, mm/s)."""

    k_psi: float = Field(0.4, gt=0)
    e0_mm: float = Field(1500.0, gt=0)
    v_mm_s: float = Field(300.0, gt=0)
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class GoalConfig(Section):
    """R2: polar law v = v_max*tanh(rho/k_rho)*cos(a), w = k_alpha*a + v*sin(a)/rho."""

    k_rho_mm: float = Field(500.0, gt=0)
    k_alpha: float = Field(1.5, gt=0)
    rho0_mm: float = Field(1000.0, gt=0)
    stop_radius_mm: float = Field(10.0, gt=0)
    full_speed_deg: float = Field(60.0, gt=0, lt=90)  # goal within this of the heading: full v
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class AvoidConfig(Section):
    """R3: pass the obstacle in the robot's path on a circle of pass_clearance_mm (mm, 1/s)."""

    influence_mm: float = Field(1800.0, gt=0)  # in context when an obstacle in the path is closer
    path_half_width_mm: float = Field(550.0, gt=0)  # echoes this far off the heading line count
    pass_clearance_mm: float = Field(650.0, gt=0)  # centre distance at which to pass an echo
    d_slow_mm: float = Field(600.0, gt=0)  # full speed above, linear to 0 at d_stop_mm
    d_stop_mm: float = Field(300.0, gt=0)
    d_safe_mm: float = Field(1000.0, gt=0)  # energy normalisation
    k_psi: float = Field(1.0, gt=0)
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _order(self) -> AvoidConfig:
        if not self.d_stop_mm < self.d_slow_mm < self.influence_mm:
            raise ValueError("need d_stop_mm < d_slow_mm < influence_mm")
        return self


class WallConfig(Section):
    """R4: w = k_psi*sin(psi) + s*v*(d - d_ref)/e0^2 (1/s, mm, mm/s)."""

    d_ref_mm: float = Field(1000.0, gt=0)
    e0_mm: float = Field(1500.0, gt=0)
    k_psi: float = Field(0.4, gt=0)
    max_dist_mm: float = Field(1500.0, gt=0)
    v_mm_s: float = Field(300.0, gt=0)
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class ControllersConfig(Section):
    """Output bounds shared by all controllers and each controller's gains."""

    v_max_mm_s: float = Field(300.0, gt=0)
    w_max_deg_s: float = Field(90.0, gt=0)
    # R1/R4 are out of context when the goal lies more than this off their line's direction
    # (the structure no longer leads there) or is nearer than goal_handover_mm.
    goal_release_deg: float = Field(75.0, gt=0, le=180)
    goal_handover_mm: float = Field(700.0, ge=0)
    corridor: CorridorConfig = CorridorConfig()
    goal: GoalConfig = GoalConfig()
    avoid: AvoidConfig = AvoidConfig()
    wall: WallConfig = WallConfig()


class DifConfig(Section):
    """DIF: prediction memory and process noise per channel (normalized R units)."""

    memory: bool = True
    q_v: float = Field(1.0, gt=0)
    q_w: float = Field(1.0, gt=0)


class SupervisorConfig(Section):
    """Energy supervisor thresholds (energy is dimensionless, per control cycle)."""

    abrupt_mode: Literal["absolute", "relative"] = "absolute"
    abrupt_delta: float = Field(0.5, gt=0)  # absolute: dV > abrupt_delta per cycle
    abrupt_ratio: float = Field(0.5, gt=0)  # relative: dV > abrupt_ratio * V_prev
    growth_eps: float = Field(1e-3, ge=0)  # low-passed dV must exceed this to count as growth
    gradual_cycles: int = Field(5, ge=1)
    lowpass_alpha: float = Field(0.3, gt=0, le=1)
    # names of configured controllers; built-in names not configured are skipped (checked
    # against fusion.controllers by the whole configuration and by FusionCore)
    never_eliminate: tuple[str, ...] = ("goal",)


class CoreSettings(Protocol):
    """What the fusion core reads of a configuration: its sections, read-only."""

    @property
    def fusion(self) -> FusionConfig: ...
    @property
    def inverse_dynamics(self) -> InverseDynamicsConfig: ...
    @property
    def perception(self) -> PerceptionConfig: ...
    @property
    def fuzzy(self) -> FuzzyConfig: ...
    @property
    def controllers(self) -> ControllersConfig: ...
    @property
    def dif(self) -> DifConfig: ...
    @property
    def supervisor(self) -> SupervisorConfig: ...
