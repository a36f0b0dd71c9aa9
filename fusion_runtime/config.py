"""Validated run-time configuration: one pydantic model per section of ``config/default.toml``.

Every tunable of the runtime lives here with its default; ``load_config`` reads a TOML file and
turns validation failures into a ``ConfigError`` naming the file and the dotted key path.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from fusion_runtime.fusion.settings import (
    CONTROLLER_NAMES,
    AvoidConfig,
    ControllersConfig,
    CorridorConfig,
    DifConfig,
    FusionConfig,
    FuzzyConfig,
    GoalConfig,
    InverseDynamicsConfig,
    PerceptionConfig,
    Section,
    SupervisorConfig,
    WallConfig,
)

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

class ConfigError(Exception):
    """A configuration file could not be read or did not validate; str names file and key."""


class RobotConfig(Section):
    """Which robot: name (used in telemetry keys), SYNC2 subtype override, parameter overrides."""

    name: str = Field("p2dx", pattern=r"^[a-z0-9_-]+$")
    subtype: str | None = None
    params: dict[str, float] = Field(default_factory=dict)


class LinkConfig(Section):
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


class LoopConfig(Section):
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


class TelemetryConfig(Section):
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


class MetricsConfig(Section):
    """Ideal values of the paper's Table 3 and the smoothness sampling period."""

    v_max_mm_s: float = Field(300.0, gt=0)
    smoothness_period_s: float = Field(0.2, gt=0)


class Config(Section):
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
