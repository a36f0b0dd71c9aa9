"""The emulator as one byte link sees it, without any I/O: bytes in, bytes out, physics steps,
link faults and the lockstep rule.

The pty/TCP server (:mod:`sim_device.serve`) and the in-process batch link
(:mod:`sim_device.batch`) both drive an :class:`EmulatorSession`, so the bytes a client gets and
the moments the world advances are decided in one place.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sim_device.emulator import LOCKSTEP_TERMINATORS, Emulator

__all__ = ["EmulatorSession", "LinkEvents"]


class LinkEvents:
    """What a front end does when a fault closes or reopens its link (no-ops by default)."""

    def link_closed(self) -> None:
        """The controller closed the link (close fault)."""

    def link_reopened(self) -> None:
        """The link accepts a client again."""


class EmulatorSession:
    """Feeds a client's bytes to the device and hands its replies to ``send_out``.

    ``send_out(data)`` delivers bytes to the client (after outgoing corruption). ``events``
    hears of close/reopen faults. ``awaiting_reply`` is the lockstep state: True from a SIP
    delivered intact until the client's cycle has ended (:meth:`client_cycle_done`).
    """

    def __init__(self, emu: Emulator, send_out: Callable[[bytes], None],
                 events: LinkEvents | None = None) -> None:
        self.emu = emu
        self._send_out = send_out
        self.events = events or LinkEvents()
        self.awaiting_reply = True
        self._bad_at_sip = 0
        self._closed_at: float | None = None  # simulated time the link was closed by a fault
        self._done_close = False  # close and reset faults happen once per run
        self._done_reset = False
        st = emu.settings
        self._per_sip_steps = max(1, round(st.sip_period_s / st.physics_dt_s))
        # Observers for measurements (must be quick): bytes as the client sent them, and
        # each SIP after it went out.
        self.on_bytes_in: Callable[[bytes], None] | None = None
        self.on_bytes_out: Callable[[bytes], None] | None = None
        self.on_sip_sent: Callable[[], None] | None = None

    @property
    def per_sip_steps(self) -> int:
        """Physics steps per SIP cycle."""
        return self._per_sip_steps

    @property
    def link_closed(self) -> bool:
        """True while a close fault keeps the link down."""
        return self._closed_at is not None

    def send(self, data: bytes) -> bool:
        """Deliver ``data`` (possibly corrupted); False when a fault damaged it on the way."""
        if not data:
            return True
        faults = self.emu.faults
        sent = faults.corrupt(data, outgoing=True) if faults.corrupts else data
        if self.on_bytes_out is not None:
            self.on_bytes_out(sent)
        self._send_out(sent)
        return sent == data

    def feed(self, data: bytes) -> None:
        """Bytes from the client (possibly corrupted on the way in) into the device."""
        if self.on_bytes_in is not None:
            self.on_bytes_in(data)
        dev = self.emu.device
        was_open = dev.is_open
        dev.receive(self.emu.faults.corrupt(data, outgoing=False), self.emu.t)
        if dev.is_open and not was_open:
            self.emu.on_open()
            # The first SIP of a session waits for the client's connect burst to end (a cycle
            # terminator such as the driver's closing PULSE) so its contents are deterministic.
            self.awaiting_reply = True
        self.send(dev.take_output())

    def client_cycle_done(self) -> bool:
        """Lockstep: a command that ends the client's cycle arrived since the last SIP."""
        return any(c in LOCKSTEP_TERMINATORS for c in self.emu.device.cycle_commands)

    def command_damaged(self) -> bool:
        """A damaged frame arrived since the last SIP."""
        dev = self.emu.device
        return dev.decoder.bad_checksum + dev.decoder.bad_count > self._bad_at_sip

    def physics_step(self) -> None:
        """One physics step, the SIP when it is due, then the link faults."""
        self.emu.step()
        if self.emu.sip_due():
            self._emit_sip()
        self._apply_faults()

    def run_steps(self, n: int, until_closed: bool = True) -> int:
        """``n`` physics steps, the same as ``n`` calls of :meth:`physics_step`; with
        ``until_closed``, fewer when the session closes (a CLOSE, a close or reset fault).
        Returns the steps run.

        With the emulator's ``stepping`` "block" (the default), the steps between two events
        run as one block (:meth:`Emulator.advance_block`): the SIP, the link faults and the
        close check happen after the block's last step, which is the step they fall on.
        "reference" runs every step through :meth:`physics_step`, as before blocks."""
        emu = self.emu
        dev = emu.device
        block = emu.settings.stepping == "block"
        link_faults = emu.faults.link_faults
        done = 0
        while done < n:
            k = 0
            if block and dev.is_open and self._closed_at is None:
                k = emu.advance_block(n - done,
                                      self._next_link_fault_s() if link_faults else math.inf)
            if k == 0:
                self.physics_step()
                done += 1
            else:
                done += k
                if emu.sip_due():
                    self._emit_sip()
                if link_faults:
                    self._apply_faults()
            if until_closed and not dev.is_open:
                break
        return done

    def _next_link_fault_s(self) -> float:
        """Session time (s) of the next reset or close fault; inf when none is pending."""
        f = self.emu.faults.settings
        due = math.inf
        if f.reset_after_s > 0 and not self._done_reset:
            due = f.reset_after_s
        if f.close_after_s > 0 and not self._done_close and f.close_after_s < due:
            due = f.close_after_s
        return due

    def _emit_sip(self) -> None:
        sip = self.emu.sip_bytes()
        # In lockstep the client is only waited for when it really got this cycle's SIP.
        self.awaiting_reply = sip is not None and self.send(sip)
        if sip is not None and not self.awaiting_reply:
            self.emu.faults.counters.corrupted_sips += 1
        if sip is not None and self.on_sip_sent is not None:
            self.on_sip_sent()
        dev = self.emu.device
        self._bad_at_sip = dev.decoder.bad_checksum + dev.decoder.bad_count

    def _apply_faults(self) -> None:
        f = self.emu.faults.settings
        dev = self.emu.device
        st = self.emu.session_t
        if f.reset_after_s > 0 and dev.is_open and not self._done_reset and st >= f.reset_after_s:
            self._done_reset = True
            self.emu.faults.counters.resets += 1
            self.send(dev.reset())
        if f.close_after_s > 0 and dev.is_open and not self._done_close and st >= f.close_after_s:
            self._done_close = True
            self.emu.faults.counters.closes += 1
            dev.close()
            self._closed_at = self.emu.t
            self.events.link_closed()
        if self._closed_at is not None and self.emu.t - self._closed_at >= f.reopen_after_s:
            self._closed_at = None
            self.events.link_reopened()
