"""Telemetry settings and the Zenoh session built from them (loopback-only by default).

Rules, in order: a standard Zenoh JSON5 file (``zenoh_config``) if given; then ``mode``,
``listen`` and ``connect`` from the settings — without a file they always apply, with a file
only where they differ from the TelemetrySettings defaults (so the file's choices survive).
Multicast scouting is set from ``multicast_scouting`` (off unless asked for), except when the
file itself mentions ``multicast``: then the file decides, as it says. A client does not listen,
so a listen endpoint asked for in client mode is an error, not silently dropped. A listen
endpoint already in use raises TelemetryConfigError naming it (no silent fallback port).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import zenoh

from fusion_runtime.telemetry.schema import TelemetryConfigError, validate_robot_name

__all__ = ["TelemetrySettings", "SettingsLike", "build_zenoh_config", "open_session", "EndpointInUse"]

_MODES = ("peer", "client", "router")


class SettingsLike(Protocol):
    """Anything with the TelemetrySettings attributes (e.g. the pydantic config section)."""

    robot: str
    mode: str
    listen: list[str]
    connect: list[str]
    multicast_scouting: bool
    zenoh_config: str | None
    accept_commands: bool
    queue_size: int
    max_payload_bytes: int
    health_period_s: float


@dataclass
class TelemetrySettings:
    """Telemetry section of the runtime configuration.

    queue_size: samples buffered between the loop and the publisher thread;
    max_payload_bytes: inputs larger than this are rejected unparsed;
    health_period_s: minimum interval (s, loop clock) between published health samples.
    """

    robot: str = "p2dx"
    mode: str = "peer"
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    zenoh_config: str | None = None
    accept_commands: bool = False
    queue_size: int = 256
    max_payload_bytes: int = 4096
    health_period_s: float = 1.0

    def __post_init__(self) -> None:
        validate_robot_name(self.robot)
        if self.mode not in _MODES:
            raise TelemetryConfigError(f"telemetry.mode {self.mode!r} is not one of {_MODES}")
        if self.queue_size < 1:
            raise TelemetryConfigError(f"telemetry.queue_size must be >= 1, got {self.queue_size}")


_DEFAULTS = TelemetrySettings()


def build_zenoh_config(settings: SettingsLike) -> zenoh.Config:
    """Build the zenoh.Config for ``settings`` (see the module docstring for precedence).

    Raises TelemetryConfigError when the file is missing or invalid or a value is rejected.
    """
    validate_robot_name(settings.robot)
    if settings.mode not in _MODES:
        raise TelemetryConfigError(f"telemetry.mode {settings.mode!r} is not one of {_MODES}")
    from_file = settings.zenoh_config is not None
    if settings.mode == "client" and list(settings.listen) not in ([], _DEFAULTS.listen):
        raise TelemetryConfigError(
            f"telemetry.listen {list(settings.listen)}: a Zenoh client does not listen; "
            "use mode 'peer' or drop the listen endpoints")
    file_sets_multicast = False
    try:
        if settings.zenoh_config is not None:
            path = Path(settings.zenoh_config)
            if not path.is_file():
                raise TelemetryConfigError(f"Zenoh config file {path} does not exist")
            config = zenoh.Config.from_file(path)
            file_sets_multicast = "multicast" in path.read_text(encoding="utf-8", errors="replace")
        else:
            config = zenoh.Config()
    except zenoh.ZError as exc:
        raise TelemetryConfigError(f"Zenoh config file {settings.zenoh_config}: {exc}") from exc
    overrides: list[tuple[str, object, object]] = [
        ("mode", settings.mode, _DEFAULTS.mode),
        ("listen/endpoints", list(settings.listen), _DEFAULTS.listen),
        ("connect/endpoints", list(settings.connect), _DEFAULTS.connect),
    ]
    for key, value, default in overrides:
        if key == "listen/endpoints" and settings.mode == "client":
            continue  # clients do not listen
        if from_file and value == default:
            continue
        _insert(config, key, value)
    if not file_sets_multicast or settings.multicast_scouting:
        _insert(config, "scouting/multicast/enabled", bool(settings.multicast_scouting))
    return config


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise TelemetryConfigError(f"Zenoh config {key} = {value!r} rejected: {exc}") from exc


class EndpointInUse(TelemetryConfigError):
    """A listen endpoint is taken by another process (which may be about to let it go)."""


def open_session(settings: SettingsLike) -> zenoh.Session:
    """Open a Zenoh session for ``settings``.

    Raises TelemetryConfigError naming the endpoint when a listen port is already in use,
    or naming mode/endpoints for any other failure to open.
    """
    config = build_zenoh_config(settings)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        message = str(exc)
        if "in use" in message:
            busy = [ep for ep in settings.listen if ep in message] or list(settings.listen)
            raise EndpointInUse(
                f"Zenoh listen endpoint {', '.join(busy)} is already in use "
                "(another p2dx runtime or zenohd?); set telemetry.listen to a free port"
            ) from exc
        raise TelemetryConfigError(
            f"cannot open Zenoh session (mode={settings.mode}, listen={list(settings.listen)}, "
            f"connect={list(settings.connect)}): {message}"
        ) from exc
