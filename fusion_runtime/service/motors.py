"""Motors on or off on request, answered only once the SIPs show the new state (FLAGS bit 0),
or with the reason after a bounded number of ENABLE commands."""

from __future__ import annotations

from collections.abc import Callable

from fusion_runtime.records import MotorsRequest

__all__ = ["MotorsSwitch"]


class MotorsSwitch:
    """One motors request at a time; ``send(enable)`` writes ENABLE 1 or 0 to the robot.

    A request sends ENABLE at once and again every ``sips_per_try`` SIPs that do not show the
    wanted state, ``tries`` times in all; then it answers with the reason. A newer request
    answers the older one as superseded. ``wanted`` is the state the user asked for last, which
    a reconnect restores.
    """

    def __init__(self, robot: str, tries: int, sips_per_try: int, wanted: bool = True) -> None:
        self.robot = robot
        self.tries = tries
        self.sips_per_try = sips_per_try
        self.wanted = wanted
        self._pending: MotorsRequest | None = None
        self._sent = 0
        self._sips = 0
        self.refused = 0

    @property
    def pending(self) -> bool:
        """Whether a request waits for the SIPs."""
        return self._pending is not None

    def request(self, req: MotorsRequest, send: Callable[[bool], None]) -> None:
        """Take ``req`` and send its first ENABLE."""
        if self._pending is not None:
            self._answer(False, None, "superseded by a newer motors request")
        self._pending = req
        self.wanted = req.enable
        self._sent = 1
        self._sips = 0
        send(req.enable)

    def on_sip(self, motors_enabled: bool, send: Callable[[bool], None]) -> None:
        """After a SIP: answer when it shows the wanted state, send ENABLE again, or give up."""
        req = self._pending
        if req is None:
            return
        if motors_enabled == req.enable:
            self._answer(True, motors_enabled, "")
            return
        self._sips += 1
        if self._sips < self.sips_per_try:
            return
        if self._sent < self.tries:
            self._sent += 1
            self._sips = 0
            send(req.enable)
            return
        self.refused += 1
        if req.enable:
            reason = (f"stayed off after {self._sent} ENABLE: check the e-stop and the MOTORS "
                      "button")
        else:
            reason = f"stayed on after {self._sent} ENABLE 0"
        self._answer(False, motors_enabled, reason)

    def cancel(self, reason: str) -> None:
        """Answer a pending request with ``reason`` (the link went, the service stops)."""
        if self._pending is not None:
            self._answer(False, None, reason)

    def _answer(self, ok: bool, motors_enabled: bool | None, reason: str) -> None:
        req = self._pending
        assert req is not None
        self._pending = None
        req.reply.send({"robot": self.robot, "enable": req.enable, "ok": ok,
                        "motors_enabled": motors_enabled, "tries": self._sent,
                        "reason": reason})
