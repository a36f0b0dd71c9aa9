"""Validated run-time configuration: one pydantic model per section of ``config/default.toml``.

Every tunable of the runtime lives here with its default; ``load_config`` reads a TOML file and
turns validation failures into a ``ConfigError`` naming the file and the dotted key path.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

__all__ = [
    "CONTROLLER_NAMES",
    "Config",
    "ConfigError",
    "load_config",
    "config_to_dict",
    "RobotConfig",
    "LinkConfig",
    "LoopConfig",
    "TelemetryConfig",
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
    "MetricsConfig",
]

#: Canonical controller order everywhere (R1..R4 of the paper).
CONTROLLER_NAMES: tuple[str, str, str, str] = ("corridor", "goal", "avoid", "wall")


class ConfigError(Exception):
    """A configuration file could not be read or did not validate; str names file and key."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _strictly_increasing(values: tuple[float, ...], what: str) -> tuple[float, ...]:
    if any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"{what} must be strictly increasing, got {list(values)}")
    return values


def _discs(values: tuple[int, ...]) -> tuple[int, ...]:
    if any(d < 0 or d > 31 for d in values):
        raise ValueError(f"sonar disc numbers must be in 0..31, got {list(values)}")
    if len(set(values)) != len(values):
        raise ValueError(f"sonar disc numbers must be unique, got {list(values)}")
    return values


# ----------------------------------------------------------------------------- other sections


class RobotConfig(_Section):
    """Which robot: name (used in telemetry keys), SYNC2 subtype override, parameter overrides."""

    name: str = Field("p2dx", pattern=r"^[a-z0-9_-]+$")
    subtype: str | None = None
    params: dict[str, float] = Field(default_factory=dict)


class LinkConfig(_Section):
    """Serial link and ARCOS connection (seconds)."""

    baud: int = Field(9600, gt=0)
    sync_timeout_s: float = Field(1.0, gt=0)
    sync_retries: int = Field(5, ge=1)
    config_window_s: float = Field(1.0, gt=0)
    sip_timeout_s: float = Field(2.0, gt=0)
    pulse_interval_s: float = Field(0.5, gt=0)
    enable_motors: bool = True
    sonar: bool = True
    # Sent after OPEN when set (SETA/SETRA, ARCOS.md §3); unset = the robot's FLASH values.
    trans_accel_mm_s2: float | None = Field(500.0, gt=0)
    trans_decel_mm_s2: float | None = Field(500.0, gt=0)
    rot_accel_deg_s2: float | None = Field(None, gt=0)
    rot_decel_deg_s2: float | None = Field(None, gt=0)


class LoopConfig(_Section):
    """Real-time loop (mm, seconds)."""

    goal_tolerance_mm: float = Field(100.0, gt=0)
    stale_after_s: float = Field(0.35, gt=0)
    hold_on_stale: bool = True
    cycle_deadline_s: float = Field(0.1, gt=0)
    max_duration_s: float = Field(600.0, gt=0)
    on_link_loss: Literal["stop", "resume"] = "stop"
    reconnect_backoff_min_s: float = Field(0.5, gt=0)
    reconnect_backoff_max_s: float = Field(5.0, gt=0)

    @model_validator(mode="after")
    def _backoff_order(self) -> LoopConfig:
        if self.reconnect_backoff_max_s < self.reconnect_backoff_min_s:
            raise ValueError("reconnect_backoff_max_s must be >= reconnect_backoff_min_s")
        return self


class TelemetryConfig(_Section):
    """Zenoh telemetry; defaults stay on loopback."""

    enabled: bool = True
    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    zenoh_config: str | None = None
    accept_commands: bool = False
    queue_size: int = Field(256, ge=1)
    max_payload_bytes: int = Field(4096, ge=64)
    health_period_s: float = Field(1.0, gt=0)


class FusionConfig(_Section):
    """Which fusion method; the priority order and strength scale of the ``priority`` method."""

    method: Literal["dif", "winner", "mean", "priority", "weighted"] = "dif"
    priority: tuple[str, ...] = ("avoid", "wall", "corridor", "goal")
    priority_r_half: float = Field(1.0, gt=0)  # R at which a controller's strength is 1/2

    @field_validator("priority")
    @classmethod
    def _is_permutation(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if sorted(v) != sorted(CONTROLLER_NAMES):
            raise ValueError(f"must be a permutation of {list(CONTROLLER_NAMES)}, got {list(v)}")
        return v


class InverseDynamicsConfig(_Section):
    """Eq. (3)-(5): model w/w_r = k/(s^2+as+b) (1/s^2, 1/s, 1/s^2) and error gains kp, kd."""

    enabled: bool = False
    k: float = Field(16.0, gt=0)
    a: float = Field(8.0, gt=0)
    b: float = Field(16.0, gt=0)
    kp: float = Field(16.0, gt=0)
    kd: float = Field(8.0, gt=0)


class MetricsConfig(_Section):
    """Ideal values of the paper's Table 3 and the smoothness sampling period."""

    safety_ideal_mm: float = Field(500.0, gt=0)
    v_max_mm_s: float = Field(300.0, gt=0)
    smoothness_period_s: float = Field(0.2, gt=0)


# ----------------------------------------------------------------------------- fusion core


class PerceptionConfig(_Section):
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


class FuzzyConfig(_Section):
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


class CorridorConfig(_Section):
    """R1: centring law w = k_psi*sin(psi) + v*q/e0^2 (1/s, mm, mm/s)."""

    k_psi: float = Field(0.4, gt=0)
    e0_mm: float = Field(1500.0, gt=0)
    v_mm_s: float = Field(300.0, gt=0)
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class GoalConfig(_Section):
    """R2: polar law v = v_max*tanh(rho/k_rho)*cos(a), w = k_alpha*a + v*sin(a)/rho."""

    k_rho_mm: float = Field(500.0, gt=0)
    k_alpha: float = Field(1.5, gt=0)
    rho0_mm: float = Field(1000.0, gt=0)
    stop_radius_mm: float = Field(10.0, gt=0)
    full_speed_deg: float = Field(60.0, gt=0, lt=90)  # goal within this of the heading: full v
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class AvoidConfig(_Section):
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


class WallConfig(_Section):
    """R4: w = k_psi*sin(psi) + s*v*(d - d_ref)/e0^2 (1/s, mm, mm/s)."""

    d_ref_mm: float = Field(1000.0, gt=0)
    e0_mm: float = Field(1500.0, gt=0)
    k_psi: float = Field(0.4, gt=0)
    max_dist_mm: float = Field(1500.0, gt=0)
    v_mm_s: float = Field(300.0, gt=0)
    r_scale_v: float = Field(1.0, gt=0)
    r_scale_w: float = Field(1.0, gt=0)


class ControllersConfig(_Section):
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


class DifConfig(_Section):
    """DIF: prediction memory and process noise per channel (normalized R units)."""

    memory: bool = True
    q_v: float = Field(1.0, gt=0)
    q_w: float = Field(1.0, gt=0)


class SupervisorConfig(_Section):
    """Energy supervisor thresholds (energy is dimensionless, per control cycle)."""

    abrupt_mode: Literal["absolute", "relative"] = "absolute"
    abrupt_delta: float = Field(0.5, gt=0)  # absolute: dV > abrupt_delta per cycle
    abrupt_ratio: float = Field(0.5, gt=0)  # relative: dV > abrupt_ratio * V_prev
    growth_eps: float = Field(1e-3, ge=0)  # low-passed dV must exceed this to count as growth
    gradual_cycles: int = Field(5, ge=1)
    lowpass_alpha: float = Field(0.3, gt=0, le=1)
    never_eliminate: tuple[str, ...] = ("goal",)

    @field_validator("never_eliminate")
    @classmethod
    def _names(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [n for n in v if n not in CONTROLLER_NAMES]
        if bad:
            raise ValueError(f"unknown controller names {bad}")
        return v


class Config(_Section):
    """The whole configuration; every section has defaults."""

    robot: RobotConfig = RobotConfig()
    link: LinkConfig = LinkConfig()
    loop: LoopConfig = LoopConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    fusion: FusionConfig = FusionConfig()
    inverse_dynamics: InverseDynamicsConfig = InverseDynamicsConfig()
    perception: PerceptionConfig = PerceptionConfig()
    fuzzy: FuzzyConfig = FuzzyConfig()
    controllers: ControllersConfig = ControllersConfig()
    dif: DifConfig = DifConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    metrics: MetricsConfig = MetricsConfig()


def _format_errors(where: str, exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        lines.append(f"{where}: {key}: {msg}" if key else f"{where}: {msg}")
    return "\n".join(lines)


def load_config(path: str | Path | None) -> Config:
    """Read and validate a TOML configuration file; ``None`` gives the defaults.

    Raises ConfigError (message ``"<file>: <dotted.key>: <problem>"``, one line per problem)
    when the file cannot be read, is not TOML, or does not validate.
    """
    if path is None:
        return Config()
    where = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from exc
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(where, exc)) from exc


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """Plain JSON-compatible dict of the configuration (tuples become lists, None stays None)."""
    return cfg.model_dump(mode="json")
