"""The emulator in a process of its own, on a pty, for a host loop that must not share the GIL
with it (the demo): started with the ``spawn`` method, stopped with SIGTERM, and leaving its
ground truth and a JSON summary of its counters behind.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Any

from sim_device.emulator import Emulator, EmulatorSettings, open_truth
from sim_device.serve import ServeOptions, Server

__all__ = ["EmulatorProcess"]


def _serve(settings: EmulatorSettings, options: ServeOptions, truth: str | None, summary: str) -> None:
    """Child process: serve until SIGTERM, then write the summary (counters, collisions)."""
    server = Server(Emulator(settings, truth=open_truth(truth)), options)
    signal.signal(signal.SIGTERM, lambda signum, frame: server.stop())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        server.run()
    finally:
        server.close()
        emu = server.emu
        c, f = emu.device.counters, emu.faults.counters
        data = {"t": emu.t, "session_t": emu.session_t, "sips": c.sips, "sessions": c.sessions,
                "collisions": emu.robot.collisions, "dropped_sips": f.dropped_sips,
                "corrupted_bytes_out": f.corrupted_bytes_out, "corrupted_bytes_in": f.corrupted_bytes_in}
        Path(summary).write_text(json.dumps(data), encoding="utf-8")


class EmulatorProcess:
    """``with EmulatorProcess(settings, options, truth, summary) as p:`` serves the emulator on
    the pty symlinked at ``options.link`` until the block ends; ``p.summary`` holds the child's
    counters afterwards."""

    def __init__(self, settings: EmulatorSettings, options: ServeOptions, truth: Path | None,
                 summary: Path, start_timeout_s: float = 30.0) -> None:
        if not options.link:
            raise ValueError("the emulator process needs options.link (the pty's symlink)")
        self.link = options.link
        self.summary_path = summary
        self.summary: dict[str, Any] = {}
        self._timeout = start_timeout_s
        ctx = multiprocessing.get_context("spawn")
        self._proc = ctx.Process(target=_serve, name="p2dx-emulator", daemon=True,
                                 args=(settings, options, str(truth) if truth else None, str(summary)))

    def __enter__(self) -> EmulatorProcess:
        self._proc.start()
        deadline = time.monotonic() + self._timeout
        while not os.path.exists(self.link):
            if not self._proc.is_alive():
                raise RuntimeError(
                    f"emulator process exited with code {self._proc.exitcode} (it is started "
                    "with 'spawn': a script that starts it needs an "
                    "`if __name__ == \"__main__\":` guard)")
            if time.monotonic() > deadline:
                self._proc.terminate()
                raise RuntimeError(f"emulator process did not open its pty within {self._timeout:g} s")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._proc.is_alive():
            self._proc.terminate()  # SIGTERM: the child stops serving and writes its summary
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)
        if self.summary_path.exists():
            self.summary = json.loads(self.summary_path.read_text(encoding="utf-8"))
