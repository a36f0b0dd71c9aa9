"""Shared test helpers: an emulated Pioneer served on a real pty (and TCP) in a background
thread, and free loopback ports."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from p2dx_bridge.driver import Driver
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions, Server


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def running_emulator(
    settings: EmulatorSettings | None = None,
    options: ServeOptions | None = None,
    emulator: Emulator | None = None,
) -> Iterator[Server]:
    """Serve an emulator (``emulator``, or one built from ``settings``) until the block ends;
    the server object gives pty path / TCP port."""
    emu = emulator or Emulator(settings or EmulatorSettings(world="open_room"))
    server = Server(emu, options or ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    try:
        yield server
    finally:
        server.stop()
        th.join(timeout=5)
        server.close()
        if th.is_alive():
            raise RuntimeError("emulator thread did not stop")


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    """Poll ``pred`` until it is true or the timeout passes; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


def wait_for(cond: Callable[[], bool], timeout: float = 5.0, step: float = 0.02) -> bool:
    """:func:`wait_until` with the keyword names the telemetry tests use."""
    return wait_until(cond, timeout, step)


def settle(drv: Driver) -> None:
    """Command a stop until two SIPs in a row report the same pose, so the body is at rest.

    While the body moves, the emulator's truth runs ahead of the last SIP (in lockstep it
    steps on as soon as a cycle's command arrives; in real time it steps between SIPs), by up
    to one cycle's travel. At rest the two agree.
    """
    last: tuple[float, float, float] | None = None
    for _ in range(100):
        sip = drv.wait_sip(1.0)
        assert sip is not None
        drv.drive(0, 0)
        st = drv.state
        assert st is not None
        pose = (st.x_mm, st.y_mm, st.heading_rad)
        if pose == last:
            return
        last = pose
    raise AssertionError("the body never came to rest")
