"""The service's Zenoh side as ``p2dx serve`` wires it: one session, the telemetry publisher
(a listener of the service) and the interface of inputs and queryables (a request source
reading the service's status and results). Anything that runs a service with Zenoh (the
command, the benchmark) builds it here."""

from __future__ import annotations

from typing import Any

from fusion_runtime.config import Config, config_to_dict
from fusion_runtime.mission import telemetry_settings
from fusion_runtime.service.service import RobotService

__all__ = ["ZenohSide"]


class ZenohSide:
    """Open the session and the publisher now (``EndpointInUse`` or TelemetryConfigError when
    it cannot be); :meth:`attach` the interface to the service once it exists; :meth:`close`
    everything (idempotent). zenoh is imported only here."""

    def __init__(self, cfg: Config) -> None:
        from fusion_runtime.telemetry.publisher import ZenohTelemetry
        from fusion_runtime.telemetry.session import open_session

        self.cfg = cfg
        settings = telemetry_settings(cfg)
        self.session: Any = open_session(settings)
        try:
            self.telemetry = ZenohTelemetry(settings, lambda: config_to_dict(cfg), lambda: {},
                                            session=self.session)
        except Exception:
            self.session.close()
            raise
        self.interface: Any = None

    def attach(self, service: RobotService) -> None:
        """Declare the inputs and queryables on the service's readers; the service then takes
        their requests."""
        from fusion_runtime.telemetry.service_api import ServiceInterface

        cfg = self.cfg
        self.interface = ServiceInterface(
            self.session, cfg.robot.name, status=service.status, result=service.result,
            known_goal=service.book.known, inbox_size=cfg.telemetry.queue_size,
            max_payload_bytes=cfg.telemetry.max_payload_bytes,
            reply_timeout_s=cfg.service.reply_timeout_s)
        service.add_source(self.interface)

    def close(self) -> None:
        """The interface, the publisher, then the session."""
        if self.interface is not None:
            self.interface.close()
            self.interface = None
        self.telemetry.close()
        if not self.session.is_closed():
            self.session.close()
