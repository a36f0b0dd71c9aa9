"""The errors of the robot interface: what a payload or a name can get wrong.

Exceptions::

    TelemetryError                      base of everything the interface and telemetry raise
    ├── TelemetryConfigError(ValueError) bad robot name, bad endpoint, port already in use
    └── PayloadError(ValueError)         a received payload is oversized, not JSON or off-schema
"""

from __future__ import annotations

__all__ = ["TelemetryError", "TelemetryConfigError", "PayloadError"]


class TelemetryError(Exception):
    """Base of every error raised by the interface and the telemetry modules."""


class TelemetryConfigError(TelemetryError, ValueError):
    """Telemetry settings that cannot work (robot name, endpoint, port in use)."""


class PayloadError(TelemetryError, ValueError):
    """A received payload was rejected; ``kind`` says why, ``suffix`` names the key suffix.

    kinds: ``"oversized"`` (more bytes than allowed, not parsed), ``"json"`` (not UTF-8 JSON),
    ``"schema"`` (valid JSON, wrong fields/types/values), ``"unknown_key"`` (no schema).
    """

    def __init__(self, suffix: str, kind: str, reason: str) -> None:
        super().__init__(f"{suffix}: {kind}: {reason}")
        self.suffix = suffix
        self.kind = kind
        self.reason = reason
