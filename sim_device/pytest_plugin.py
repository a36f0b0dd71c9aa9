"""A pytest plugin for integrators: an emulated Pioneer 2DX as a fixture, so that your own
Pioneer software can be tested at the protocol level (docs/testing-your-client.md).

Installed with p2dx-fusion as the ``pytest11`` entry point ``p2dx_emulator``: any test run in
an environment where the package is installed gets the fixtures.

- ``emulated_pioneer``: one emulator serving ARCOS on a real pty (or TCP), configured by the
  ``@pytest.mark.p2dx_emulator(world=..., model=..., pose=..., seed=..., faults=...,
  link="pty"|"tcp", clock="realtime"|"lockstep"|SPEED, truth=True)`` marker;
- ``emulated_pioneer_factory``: a callable taking the same keywords, for several robots or
  settings chosen inside the test.

Each :class:`EmulatedPioneer` gives ``port`` (what a client opens: the pty's path, or
``socket://127.0.0.1:PORT``), ``truth()`` (the ground-truth rows so far: true pose mm/rad,
collisions, body clearance mm) and ``true_pose`` (mm, mm, rad). Everything is stopped and
closed at the end of the test.
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import pytest

from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.faults import FaultSettings
from sim_device.serve import ServeOptions, Server

__all__ = ["EmulatedPioneer", "PioneerFactory", "emulated_pioneer", "emulated_pioneer_factory"]

_MARKER = "p2dx_emulator"


@dataclass
class EmulatedPioneer:
    """One emulated robot being served; ``port`` is what your client opens."""

    port: str
    emulator: Emulator
    server: Server
    truth_path: Path | None
    _truth_fh: IO[str] | None = field(default=None, repr=False)
    _thread: threading.Thread | None = field(default=None, repr=False)

    def truth(self) -> list[dict[str, Any]]:
        """The ground-truth rows written so far (one per SIP cycle: t s, x_mm, y_mm, th_rad,
        collisions, in_contact, clearance_mm; empty without ``truth=True``)."""
        if self._truth_fh is None or self.truth_path is None:
            return []
        self._truth_fh.flush()
        rows = []
        for line in self.truth_path.read_text(encoding="utf-8").splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a row being written
        return rows

    @property
    def true_pose(self) -> tuple[float, float, float]:
        """The robot's true pose in the world (mm, mm, rad)."""
        x, y, th = self.emulator.robot.true_pose
        return float(x), float(y), float(th)

    def stop(self) -> None:
        """Stop serving and close the pty/socket and the truth file. Idempotent."""
        if self._thread is not None:
            self.server.stop()
            self._thread.join(timeout=5.0)
            self.server.close()
            self._thread = None
        if self._truth_fh is not None:
            self._truth_fh.close()
            self._truth_fh = None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PioneerFactory:
    """Builds and serves emulated Pioneers; every one is stopped by :meth:`close`."""

    def __init__(self, folder: Path) -> None:
        self._folder = folder
        self._made: list[EmulatedPioneer] = []

    def __call__(self, world: str = "office", model: str = "p2dx",
                 pose: tuple[float, float, float] | None = None, seed: int = 0,
                 faults: FaultSettings | None = None, link: str = "pty",
                 clock: str | float = "realtime", truth: bool = True,
                 settings: EmulatorSettings | None = None) -> EmulatedPioneer:
        """Serve one emulated Pioneer.

        Args:
            world: a built-in world's name or an ARIA .map file.
            model: p2dx, p3dx, p3dx-sh or p2de.
            pose: start pose (mm, mm, deg); None = the world's start.
            seed: the seed of every random choice (sonar noise, faults).
            faults: what to break (sim_device.faults.FaultSettings).
            link: "pty" (a real pseudo-terminal) or "tcp" (127.0.0.1, a free port).
            clock: "realtime", "lockstep" (one SIP per client command) or a speed-up factor.
            truth: write ground-truth rows (``EmulatedPioneer.truth()``).
            settings: full EmulatorSettings instead of the keywords above.
        """
        if link not in ("pty", "tcp"):
            raise ValueError(f"link must be 'pty' or 'tcp', got {link!r}")
        cfg = settings or EmulatorSettings(world=world, model=model, pose=pose, seed=seed,
                                           faults=faults or FaultSettings())
        n = len(self._made)
        truth_path = self._folder / f"truth-{n}.jsonl" if truth else None
        fh = truth_path.open("w", encoding="utf-8") if truth_path is not None else None
        lockstep = clock == "lockstep"
        speed = 1.0 if isinstance(clock, str) else float(clock)
        if isinstance(clock, str) and clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be 'realtime', 'lockstep' or a speed, got {clock!r}")
        tcp = ("127.0.0.1", _free_port()) if link == "tcp" else None
        options = ServeOptions(link=str(self._folder / f"pioneer-{n}") if link == "pty" else None,
                               pty=link == "pty", tcp=tcp, lockstep=lockstep, speed=speed)
        emu = Emulator(cfg, truth=fh)
        server = Server(emu, options)
        if options.link is not None:
            port = options.link
        else:
            assert tcp is not None
            port = f"socket://{tcp[0]}:{tcp[1]}"
        thread = threading.Thread(target=server.run, name=f"emulated-pioneer-{n}", daemon=True)
        robot = EmulatedPioneer(port, emu, server, truth_path, fh, thread)
        thread.start()
        self._made.append(robot)
        return robot

    def close(self) -> None:
        """Stop every robot made."""
        for robot in self._made:
            robot.stop()
        self._made.clear()


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker that configures ``emulated_pioneer``."""
    config.addinivalue_line(
        "markers", f"{_MARKER}(**settings): settings of the emulated_pioneer fixture (world, "
                   "model, pose, seed, faults, link, clock, truth)")


@pytest.fixture
def emulated_pioneer_factory(tmp_path: Path) -> Iterator[Callable[..., EmulatedPioneer]]:
    """A factory of emulated Pioneers (see PioneerFactory.__call__), all stopped after the
    test."""
    factory = PioneerFactory(tmp_path)
    try:
        yield factory
    finally:
        factory.close()


@pytest.fixture
def emulated_pioneer(request: pytest.FixtureRequest,
                     emulated_pioneer_factory: PioneerFactory) -> EmulatedPioneer:
    """One emulated Pioneer, configured by the test's ``p2dx_emulator`` marker."""
    marker = request.node.get_closest_marker(_MARKER)
    kwargs = dict(marker.kwargs) if marker is not None else {}
    return emulated_pioneer_factory(**kwargs)
