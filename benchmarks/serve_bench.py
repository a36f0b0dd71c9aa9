"""`p2dx serve` as a lab runs it, against the emulator on a real pty in real time (10 Hz), with
everything on: Zenoh telemetry (state, fusion, command, health, nav/feedback, nav/result), the
service's inputs (cmd_vel, nav/goal, ...), a run folder per goal and ``events.jsonl``, and a
client subscribed to ``p2dx/<robot>/**`` that counts what it receives.

The same two figures as the ``loop`` benchmark (benchmarks/loop_bench.py), per window of the
service's modes:
- SIP in -> command out as the emulator sees it (last SIP byte written -> first VEL/RVEL byte
  read: :class:`benchmarks.latency_bench.TimedServer`), the latency the robot feels;
- the service's own compute per cycle (what ``RobotService`` keeps for health's
  ``cycle_p50_us``/``cycle_p99_us``: SIP decoded -> command written), p50 and p99.

Windows, one after another in one session: ``idle`` (VEL 0 per SIP), ``teleop`` (the client
streams cmd_vel at 10 Hz; the sonar limiter runs every cycle) and ``navigate`` (the headline
figures: goals sent over nav/goal one after another, the next one preempting the active goal
before it ends, so that the window's cycles are navigate-mode cycles; how many were not is
counted). The emulator and the client run in this process, the service in a spawned process,
wired as ``p2dx serve`` wires it (fusion_runtime/cli/serve.py). Each compute sample is tagged
there with the service's mode and the host's monotonic clock, which both processes share.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import tempfile
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.fleet_bench import free_port
from benchmarks.latency_bench import LatencyLog, TimedServer
from benchmarks.machine_floor import machine_floor
from benchmarks.stats import percentile
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions

__all__ = ["ServeBenchOptions", "run_serve_bench", "service_process", "WINDOWS"]

#: the measured windows, in the order they run
WINDOWS = ("idle", "teleop", "navigate")

_TARGETS = {"p99_ms": 2.0, "compute_p99_us": 500.0}


@dataclass(frozen=True, slots=True)
class ServeBenchOptions:
    """Window lengths (host seconds at 10 Hz), the world and the goals (mm, odometry frame)."""

    navigate_s: float = 30.0
    idle_s: float = 10.0
    teleop_s: float = 10.0
    world: str = "office"
    goals_mm: tuple[tuple[float, float], ...] = ((6000.0, 0.0), (1000.0, 0.0))  # the corridor
    preempt_m: float = 0.5  # the next goal is sent when the active one is this close (m)
    teleop_mm_s: float = 300.0  # along the office corridor, under the sonar limiter
    floor_samples: int = 100  # paced samples of the machine-floor work after the session
    robot: str = "serve-bench"
    connect_timeout_s: float = 30.0


class _TaggedCompute(deque[float]):
    """The service's compute deque, also logging (host monotonic s, mode, compute s) for each
    cycle, so that a window's cycles can be told apart by mode."""

    def __init__(self, service: Any, maxlen: int | None) -> None:
        super().__init__(maxlen=maxlen)
        self._service = service
        self.log: list[tuple[float, str, float]] = []

    def append(self, x: float) -> None:
        super().append(x)
        self.log.append((time.monotonic(), self._service.mode, x))


def service_process(port: str, zenoh_port: int, runs_dir: str, robot: str, stop: Any,
                    results: Any) -> None:
    """The service with its Zenoh telemetry and inputs, as `p2dx serve` wires them, until
    ``stop`` is set; then its tagged compute samples and counters go on ``results``."""
    from fusion_runtime.config import Config, config_to_dict
    from fusion_runtime.mission import telemetry_settings
    from fusion_runtime.service.service import RobotService
    from fusion_runtime.telemetry.publisher import ZenohTelemetry
    from fusion_runtime.telemetry.service_api import ServiceInterface
    from fusion_runtime.telemetry.session import open_session

    cfg = Config()
    cfg = cfg.model_copy(update={
        "robot": cfg.robot.model_copy(update={"name": robot}),
        "telemetry": cfg.telemetry.model_copy(update={
            "enabled": True, "listen": (f"tcp/127.0.0.1:{zenoh_port}",)}),
    })
    settings = telemetry_settings(cfg)
    session = open_session(settings)
    tel = ZenohTelemetry(settings, lambda: config_to_dict(cfg), lambda: {}, session=session)
    api: Any = None
    lines: list[str] = []
    try:
        service = RobotService(port, cfg, runs_dir=Path(runs_dir), listeners=[tel],
                               inputs=lambda: api.poll() if api is not None else [],
                               log=lines.append)
        api = ServiceInterface(session, robot, status=service.status, result=service.result,
                               known_goal=service.book.known,
                               inbox_size=cfg.telemetry.queue_size,
                               max_payload_bytes=cfg.telemetry.max_payload_bytes,
                               reply_timeout_s=cfg.service.reply_timeout_s)
        service.telemetry_dropped = lambda: int(tel.dropped)
        service.rejected_inputs = lambda: int(api.rejected_total)
        # RobotService keeps its per-cycle compute in this private deque (health's
        # cycle_p50_us / cycle_p99_us); the tagged one keeps the same values, with the mode
        tagged = _TaggedCompute(service, service._compute.maxlen)
        service._compute = tagged

        def stop_when_asked() -> None:
            stop.wait()
            service.stop()

        threading.Thread(target=stop_when_asked, name="bench-stop", daemon=True).start()
        service.run()
        results.put({"compute": tagged.log, "cycles": service.cycles,
                     "telemetry_dropped": int(tel.dropped),
                     "rejected_inputs": int(api.rejected_total), "log": lines[-20:]})
    finally:
        if api is not None:
            api.close()
        tel.close()
        if not session.is_closed():
            session.close()


class _Listener:
    """The client's subscription to ``p2dx/<robot>/**``: samples counted by key, the last
    state's mode and the last health (parsed on Zenoh's threads)."""

    def __init__(self, robot: str) -> None:
        self._prefix = f"p2dx/{robot}/"
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.mode = ""
        self.health: dict[str, Any] = {}
        self._changed = threading.Condition(self._lock)

    def __call__(self, sample: Any) -> None:
        key = str(sample.key_expr).removeprefix(self._prefix)
        if key in ("state", "health"):
            body = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.counts[key] += 1
            if key == "state":
                self.mode = str(body.get("mode", ""))
                self._changed.notify_all()
            elif key == "health":
                self.health = body

    def wait_mode(self, mode: str, timeout_s: float) -> bool:
        """Whether a state in ``mode`` arrived within ``timeout_s``."""
        with self._changed:
            return self._changed.wait_for(lambda: self.mode == mode, timeout_s)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)


@dataclass(frozen=True, slots=True)
class _Window:
    name: str
    t0: float  # host monotonic s
    t1: float
    log0: LatencyLog
    log1: LatencyLog
    received: dict[str, int]


def _spread(values: list[float], unit: str) -> dict[str, Any]:
    """n, p50 (the median), p99 and the range of one window's samples."""
    return {"n": len(values), f"p50_{unit}": percentile(values, 50.0),
            f"p99_{unit}": percentile(values, 99.0),
            f"min_{unit}": min(values) if values else math.nan,
            f"max_{unit}": max(values) if values else math.nan}


def _window_figures(w: _Window, compute: list[tuple[float, str, float]]) -> dict[str, Any]:
    lat_ms = [x / 1e6 for x in w.log1.latencies_ns[len(w.log0.latencies_ns):]]
    inside = [(mode, s) for t, mode, s in compute if w.t0 <= t < w.t1]
    mine = [s * 1e6 for mode, s in inside if mode == w.name]
    latency = _spread(lat_ms, "ms")
    latency.update({"missed": w.log1.missed - w.log0.missed,
                    "late": sum(1 for x in lat_ms if x > 100.0)})
    return {"seconds": w.t1 - w.t0, "latency": latency, "compute": _spread(mine, "us"),
            "cycles_in_mode": len(mine), "cycles_other_mode": len(inside) - len(mine),
            "samples_received": w.received}


def _connect(name: str, endpoint: str, deadline: float) -> Any:
    """A p2dx_client.Robot on the service's endpoint, retried until it listens."""
    from p2dx_client import ClientError, Robot

    while True:
        try:
            return Robot(name, connect=[endpoint])
        except ClientError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


class _Session:
    """The client side of one benchmark session: windows measured one after another."""

    def __init__(self, server: TimedServer, robot: Any, listener: _Listener) -> None:
        self.server = server
        self.robot = robot
        self.listener = listener
        self.windows: list[_Window] = []
        self._t0 = 0.0
        self._log0 = LatencyLog()
        self._rx0: dict[str, int] = {}

    def begin(self) -> None:
        self._t0 = time.monotonic()
        self._log0 = self.server.snapshot()
        self._rx0 = self.listener.snapshot()

    def end(self, name: str) -> None:
        rx = self.listener.snapshot()
        self.windows.append(_Window(name, self._t0, time.monotonic(), self._log0,
                                    self.server.snapshot(),
                                    {k: v - self._rx0.get(k, 0) for k, v in rx.items()}))

    def idle(self, seconds: float) -> None:
        self.begin()
        time.sleep(seconds)
        self.end("idle")

    def teleop(self, seconds: float, v_mm_s: float) -> None:
        self.robot.teleop(v_mm_s, 0.0)
        if not self.listener.wait_mode("teleop", 10.0):
            raise RuntimeError("serve bench: the service never went to teleop")
        self.begin()
        time.sleep(seconds)
        self.end("teleop")
        self.robot.teleop_stop()
        if not self.listener.wait_mode("idle", 10.0):  # the deadman: 0.5 s without cmd_vel
            raise RuntimeError("serve bench: the service stayed in teleop")

    def navigate(self, seconds: float, goals: tuple[tuple[float, float], ...],
                 preempt_m: float) -> dict[str, Any]:
        """Goals one after another for ``seconds``: the next one is sent when the active one
        has ended or is within ``preempt_m`` of its goal (it then preempts it)."""
        handles = []
        k = 0

        def send() -> Any:
            nonlocal k
            x, y = goals[k % len(goals)]
            k += 1
            handle = self.robot.goto((x / 1000.0, y / 1000.0))
            handles.append(handle)
            return handle

        active = send()
        if not self.listener.wait_mode("navigate", 10.0):
            raise RuntimeError("serve bench: the service never went to navigate")
        self.begin()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            fb = active.feedback(timeout_s=min(0.05, max(0.0, end - time.monotonic())))
            if active.done or (fb is not None and fb.distance_remaining_m < preempt_m):
                active = send()
        self.end("navigate")
        self.robot.cancel()
        time.sleep(0.3)  # the last results arrive
        outcomes = Counter(h.result.outcome for h in handles if h.result is not None)
        return {"sent": len(handles), "outcomes": dict(outcomes)}


def run_serve_bench(opts: ServeBenchOptions) -> dict[str, Any]:
    """Emulator and client here (real time), the service in a spawned process; figures in ms
    and µs, the navigate window's at the top level as in the ``loop`` benchmark.

    Raises RuntimeError when the service never commanded the robot or reported nothing.
    """
    from p2dx_interface import keys

    server = TimedServer(Emulator(EmulatorSettings(world=opts.world)), ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    stop = ctx.Event()
    zport = free_port()
    report: dict[str, Any] | None = None
    robot: Any = None
    with tempfile.TemporaryDirectory(prefix="p2dx-serve-bench-") as tmp:
        proc = ctx.Process(target=service_process,
                           args=(server.pty_path, zport, tmp, opts.robot, stop, results))
        proc.start()
        try:
            deadline = time.monotonic() + opts.connect_timeout_s
            robot = _connect(opts.robot, f"tcp/127.0.0.1:{zport}", deadline)
            listener = _Listener(opts.robot)
            sub = robot.session.declare_subscriber(keys.key_for(opts.robot, "**"), listener)
            if not listener.wait_mode("idle", max(0.0, deadline - time.monotonic())):
                raise RuntimeError(f"serve bench: no state from the service on {server.pty_path}")
            time.sleep(1.0)  # settle after the connect
            bench = _Session(server, robot, listener)
            bench.idle(opts.idle_s)
            bench.teleop(opts.teleop_s, opts.teleop_mm_s)
            goals = bench.navigate(opts.navigate_s, opts.goals_mm, opts.preempt_m)
            health = dict(listener.health)
            received = listener.snapshot()
            sub.undeclare()
            stop.set()
            try:
                report = results.get(timeout=20.0)
            except queue.Empty:
                raise RuntimeError("serve bench: the service reported nothing") from None
        finally:
            stop.set()
            if robot is not None:
                robot.close()
            proc.join(10)
            if proc.is_alive():
                proc.terminate()
                proc.join(5)
            server.stop()
            th.join(5)
            server.close()
    assert report is not None
    if not server.snapshot().first_command_ns:
        raise RuntimeError("serve bench: the service sent no command")
    windows = {w.name: _window_figures(w, report["compute"]) for w in bench.windows}
    nav = windows["navigate"]
    out: dict[str, Any] = {
        "p50_ms": nav["latency"]["p50_ms"], "p99_ms": nav["latency"]["p99_ms"],
        "samples": nav["latency"]["n"], "missed": nav["latency"]["missed"],
        "compute_p50_us": nav["compute"]["p50_us"], "compute_p99_us": nav["compute"]["p99_us"],
        "compute_samples": nav["compute"]["n"],
        "windows": windows,
        "goals": goals,
        "cycles": report["cycles"],
        "telemetry_dropped": report["telemetry_dropped"],
        "rejected_inputs": report["rejected_inputs"],
        "samples_received": received,
        "health": {k: health.get(k) for k in ("cycle_p50_us", "cycle_p99_us", "cycles")},
        "listeners": "Zenoh telemetry + service inputs + run folders + client on p2dx/<robot>/**",
        "targets": dict(_TARGETS),
        "targets_met": {"p99_ms": nav["latency"]["p99_ms"] <= _TARGETS["p99_ms"],
                        "compute_p99_us": nav["compute"]["p99_us"] <= _TARGETS["compute_p99_us"]},
        "floor": machine_floor(opts.floor_samples),
    }
    return out


if __name__ == "__main__":
    print(json.dumps(run_serve_bench(ServeBenchOptions(navigate_s=5, idle_s=2, teleop_s=2,
                                                       floor_samples=10)), indent=1))
