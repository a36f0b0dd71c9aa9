"""The batch link: the host's driver and the emulated controller in one process, joined through
the shared codec with no pty, no thread and no sleeping.

The bytes are those of the pty path (the same :class:`~sim_device.session.EmulatorSession`
builds them, with the same fault injection), and the world advances by the lockstep rule: one
SIP cycle once the client has ended its cycle. Here the client ends its cycle by waiting for
input (a read that finds nothing), since it cannot wait without having said everything. The
host's clock is the emulator's: a read that waits lets simulated time pass, so every timeout
in the driver is counted in simulated seconds and a run is the same on any machine.
"""

from __future__ import annotations

import math

from p2dx_bridge.errors import PortOpenError, TransportError
from sim_device.emulator import Emulator
from sim_device.session import EmulatorSession, LinkEvents

__all__ = ["BatchLink"]

# Longest a closed link keeps a connecting host waiting before it says "not there" (sim s).
_REOPEN_WAIT_S = 30.0


class BatchLink(LinkEvents):
    """A link (the driver's ``read``/``write`` interface) straight into ``emu``.

    Give the driver ``clock=link.clock``, ``sleep=link.sleep`` and ``link_factory=link.open``.
    """

    kind = "batch"
    is_serial = False

    def __init__(self, emu: Emulator, name: str = "batch") -> None:
        self.emu = emu
        self.url = f"batch:{name}"
        self.baud = 9600
        self._rx = bytearray()
        self._down = False  # a close fault took the link away
        self._open = False
        self.session = EmulatorSession(emu, self._rx.extend, self)

    # ---------------------------------------------------------------- clock
    def clock(self) -> float:
        """The host's clock: the emulator's simulated time (s)."""
        return self.emu.t

    def sleep(self, seconds: float) -> None:
        """The host waits: the world runs for ``seconds`` (rounded up to physics steps)."""
        self._run_for(seconds)

    def _run_for(self, seconds: float) -> None:
        dt = self.emu.settings.physics_dt_s
        self.session.run_steps(max(1, math.ceil(seconds / dt - 1e-9)), until_closed=False)

    # ------------------------------------------------------------ link API
    def open(self, url: str = "", baud: int = 9600) -> BatchLink:
        """The driver's link factory: this link, once it is up (a closed link is waited for,
        up to 30 simulated seconds, as a host retrying its port would)."""
        waited = 0.0
        while self._down and waited < _REOPEN_WAIT_S:
            self._run_for(0.1)
            waited += 0.1
        if self._down:
            raise PortOpenError(f"{self.url}: link closed")
        self._open = True
        self._rx.clear()
        self.baud = baud
        return self

    def read(self, timeout_s: float = 0.05) -> bytes:
        """What the emulator said; when it has said nothing, the world advances first: one SIP
        cycle in a session (the lockstep rule), ``timeout_s`` of idle time outside one."""
        self._check()
        if not self._rx:
            if self.emu.device.is_open:
                # a close fault closes the device too: the cycle stops at the close
                self.session.run_steps(self.session.per_sip_steps)
            else:
                self._run_for(timeout_s)
            self._check()
        data = bytes(self._rx)
        self._rx.clear()
        return data

    def write(self, data: bytes) -> None:
        """Hand ``data`` to the controller."""
        self._check()
        self.session.feed(bytes(data))

    def close(self) -> None:
        """The host let go of the port (the controller keeps running)."""
        self._open = False

    def _check(self) -> None:
        if self._down or not self._open:
            raise TransportError(f"{self.url}: link {'closed' if self._down else 'not open'}")

    # -------------------------------------------------------------- faults
    def link_closed(self) -> None:
        self._down = True
        self._rx.clear()

    def link_reopened(self) -> None:
        self._down = False
