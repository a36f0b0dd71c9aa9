"""SIP-to-command latency over a real pty, measured on the emulator's side
(last SIP byte written -> the client's VEL/RVEL bytes read). The emulator runs in real time in
this process; the client (Driver + FusionCore: wait_sip -> step -> drive) in a subprocess."""

from __future__ import annotations

import gc
import multiprocessing as mp
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from p2dx_benchmarks.stats import percentile
from p2dx_bridge.commands import Command
from p2dx_bridge.framing import Frame, FrameDecoder
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions, Server

__all__ = [
    "LatencyBenchOptions",
    "LatencyLog",
    "TimedServer",
    "client_loop",
    "latency_summary",
    "run_latency_bench",
]

_MOTION = frozenset({Command.VEL, Command.RVEL})


@dataclass(slots=True)
class LatencyLog:
    """Emulator-side timings: one latency (ns) per SIP answered, and SIPs never answered."""

    latencies_ns: list[int] = field(default_factory=list)
    sips: int = 0
    missed: int = 0
    first_command_ns: int = 0


class TimedServer(Server):
    """A ``Server`` that stamps each SIP write and the first motion command read after it.

    A SIP followed by another SIP with no VEL/RVEL in between counts as missed (only once the
    client has sent its first motion command, i.e. the mission loop has started).
    """

    def __init__(self, emulator: Emulator, options: ServeOptions) -> None:
        super().__init__(emulator, options)
        self.log = LatencyLog()
        self._cmd_decoder = FrameDecoder()
        self._sip_ns = 0  # 0 = no SIP waiting for its command
        self._lock = threading.Lock()
        self.session.on_sip_sent = self._sip_sent
        self.session.on_bytes_in = self._bytes_in

    def _sip_sent(self) -> None:
        now = time.perf_counter_ns()
        with self._lock:
            if self._sip_ns and self.log.first_command_ns:
                self.log.missed += 1
            self._sip_ns = now
            if self.log.first_command_ns:
                self.log.sips += 1

    def _bytes_in(self, data: bytes) -> None:
        now = time.perf_counter_ns()
        for ev in self._cmd_decoder.feed(data):
            if type(ev) is Frame and ev.packet_id in _MOTION:
                with self._lock:
                    if not self.log.first_command_ns:
                        self.log.first_command_ns = now
                    elif self._sip_ns:
                        self.log.latencies_ns.append(now - self._sip_ns)
                    self._sip_ns = 0
                break

    def snapshot(self) -> LatencyLog:
        """A copy of the log so far."""
        with self._lock:
            return LatencyLog(list(self.log.latencies_ns), self.log.sips, self.log.missed,
                              self.log.first_command_ns)


def client_loop(port: str, seconds: float, goal_mm: tuple[float, float]) -> None:
    """The minimal real loop: connect, then wait_sip -> FusionCore.step -> drive for ``seconds``."""
    from fusion_runtime.config import Config
    from fusion_runtime.fusion.core import FusionCore
    from p2dx_bridge.driver import Driver

    with Driver(port) as drv:
        info = drv.connect()
        core = FusionCore(Config(), info.params.sonar_poses)
        core.set_goal(goal_mm)
        st = drv.state
        if st is None:
            return
        lc = Config().loop
        gc.freeze()  # as fusion_runtime.loop.ControlLoop.run does
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            sip = drv.wait_sip()
            if sip is None:
                continue
            now = drv.robot_clock.sip_s
            rec = core.step(now, st.x_mm, st.y_mm, st.heading_rad, st.v_mm_s, st.w_deg_s,
                            st.held_ranges(now, lc.sonar_max_age_s, lc.sonar_hold_s))
            drv.drive(int(round(rec.fused_v_mm_s)), int(round(rec.fused_w_deg_s)))


@dataclass(frozen=True, slots=True)
class LatencyBenchOptions:
    """Measured run length (s, after the client's first command) and the world."""

    seconds: float = 20.0
    world: str = "office"
    goal_mm: tuple[float, float] = (12000.0, 5000.0)
    connect_timeout_s: float = 20.0


def latency_summary(log: LatencyLog, late_ms: float = 100.0) -> dict[str, Any]:
    """p50/p99/max (ms) of a log, counts, and how many were late (> ``late_ms``) or missed."""
    ms = [x / 1e6 for x in log.latencies_ns]
    return {
        "p50_ms": percentile(ms, 50.0),
        "p99_ms": percentile(ms, 99.0),
        "max_ms": max(ms) if ms else float("nan"),
        "samples": len(ms),
        "sips": log.sips,
        "missed": log.missed,
        "late": sum(1 for x in ms if x > late_ms),
    }


def run_latency_bench(opts: LatencyBenchOptions) -> dict[str, Any]:
    """Emulator here (real time), client in a spawned process; returns latency figures (ms).

    Raises RuntimeError when the client never sent a motion command.
    """
    server = TimedServer(Emulator(EmulatorSettings(world=opts.world)), ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=client_loop,
                       args=(server.pty_path, opts.seconds + opts.connect_timeout_s, opts.goal_mm))
    proc.start()
    try:
        deadline = time.monotonic() + opts.connect_timeout_s
        while not server.snapshot().first_command_ns and time.monotonic() < deadline:
            time.sleep(0.05)
        if not server.snapshot().first_command_ns:
            raise RuntimeError(f"latency bench: client on {server.pty_path} sent no command")
        time.sleep(opts.seconds)
        log = server.snapshot()
    finally:
        proc.terminate()
        proc.join(5)
        server.stop()
        th.join(5)
        server.close()
    out = latency_summary(log)
    out["context"] = "at 9600 baud one VEL command alone takes 9.4 ms on the wire (ARCOS.md 7)"
    out["targets"] = {"p99_ms": 2.0}
    return out
