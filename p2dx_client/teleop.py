"""The teleop stream: a thread that puts the current speeds on ``cmd_vel`` at a steady rate.

The service stops the robot when no ``cmd_vel`` arrives for ``teleop.timeout_s`` (0.5 s by
default), so the speeds are sent again every period, not only when they change; a change is
sent at once. The thread schedules against deadlines on a monotonic clock, so a slow put
does not make the rate drift.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

from p2dx_client.errors import ClientError
from p2dx_interface import CmdVelInput

__all__ = ["CmdVelStreamer"]


class CmdVelStreamer:
    """Streams CmdVelInput on ``key`` at ``rate_hz`` from :meth:`set` until :meth:`stop`.

    clock: a monotonic clock in seconds (the thread's deadlines). ``sent`` counts the
    commands put; ``error`` holds the Zenoh error that ended the stream, if one did.
    """

    def __init__(self, session: zenoh.Session, key: str, rate_hz: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"teleop rate must be > 0 Hz, got {rate_hz}")
        self._key = key
        self._period_s = 1.0 / rate_hz
        self._clock = clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._command = CmdVelInput(v_mm_s=0.0, w_deg_s=0.0)
        self._running = False
        self._thread: threading.Thread | None = None
        self.sent = 0
        self.error: str | None = None
        try:
            self._publisher = session.declare_publisher(key, express=True)
        except zenoh.ZError as exc:
            raise ClientError(f"cannot publish on {key}: {exc}") from exc

    @property
    def streaming(self) -> bool:
        """True while the thread sends."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def command(self) -> CmdVelInput:
        """The speeds being streamed (mm/s, deg/s)."""
        return self._command

    def set(self, v_mm_s: float, w_deg_s: float) -> None:
        """Stream ``v_mm_s`` (mm/s forward) and ``w_deg_s`` (deg/s counter-clockwise) from now
        on, starting the thread if needed. Raises pydantic's ValidationError (a ValueError)
        for speeds out of CmdVelInput's range or not finite."""
        command = CmdVelInput(v_mm_s=float(v_mm_s), w_deg_s=float(w_deg_s))
        with self._lock:
            self._command = command
            if self._thread is not None:
                self._wake.set()  # the thread sends the new speeds at once
                return
            self._running = True
            self._wake.clear()
            self._thread = threading.Thread(target=self._run, name="p2dx-client-teleop",
                                            daemon=True)
            self._thread.start()

    def stop(self, send_zero: bool = True) -> None:
        """End the stream (joins the thread), then put one zero command if ``send_zero``:
        nothing is sent after that zero."""
        with self._lock:
            thread, self._thread = self._thread, None
            self._running = False
            self._command = CmdVelInput(v_mm_s=0.0, w_deg_s=0.0)
        self._wake.set()
        if thread is not None:
            thread.join(timeout=5.0)
        if send_zero:
            self._put(self._command)

    def close(self) -> None:
        """Stop (with one zero command if it was streaming) and undeclare the publisher."""
        if self._thread is not None:
            self.stop(send_zero=True)
        self._publisher.undeclare()

    def _put(self, command: CmdVelInput) -> bool:
        try:
            self._publisher.put(command.model_dump_json().encode())
        except zenoh.ZError as exc:
            self.error = f"{self._key}: {exc}"
            return False
        self.sent += 1
        return True

    def _run(self) -> None:
        deadline = self._clock()
        while True:
            with self._lock:
                if not self._running:
                    return
                command = self._command
            if not self._put(command):
                return
            now = self._clock()
            deadline += self._period_s
            if deadline < now:  # fell behind (a stalled put): keep the period from now
                deadline = now + self._period_s
            if self._wake.wait(max(0.0, deadline - now)):
                self._wake.clear()
                deadline = self._clock()  # a new command goes out at once
