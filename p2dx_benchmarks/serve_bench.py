"""`p2dx serve` as a lab runs it, against the emulator on a real pty in real time (10 Hz), with
everything on: Zenoh telemetry (state, fusion, command, health, nav/feedback, nav/result), the
service's inputs (cmd_vel, nav/goal, ...), a run folder per goal and ``events.jsonl``, and a
client subscribed to ``p2dx/<robot>/**`` that counts what it receives.

The same two figures as the ``loop`` benchmark (p2dx_benchmarks/loop_bench.py), per window of the
service's modes:
- SIP in -> command out as the emulator sees it (last SIP byte written -> first VEL/RVEL byte
  read: :class:`p2dx_benchmarks.latency_bench.TimedServer`), the latency the robot feels;
- the service's own compute per cycle (what ``RobotService`` keeps for health's
  ``cycle_p50_us``/``cycle_p99_us``: SIP decoded -> command written), p50 and p99.

Windows, one after another in one session: ``idle`` (VEL 0 per SIP), ``teleop`` (the client
streams cmd_vel at 10 Hz; the sonar limiter runs every cycle) and ``navigate`` (the headline
figures: goals sent over nav/goal one after another, the next one preempting the active goal
before it ends, so that the window's cycles are navigate-mode cycles; how many were not is
counted). The emulator and the client run in this process, the service in a spawned process,
wired as ``p2dx serve`` wires it (fusion_runtime/cli/serve.py). Each compute sample is tagged
there with the service's mode and the host's monotonic clock, which both processes share.

The ROS 2 variant (``p2dx bench --only serve_ros2``, :attr:`ServeBenchOptions.ros2`) runs the
same windows with the service also a ROS 2 node, as ``p2dx serve --ros2`` wires it
(:class:`fusion_runtime.ros2.bridge.RosBridge` a listener and a request source, on its own
ROS_DOMAIN_ID), and an rclpy subscriber in a third (spawned) process subscribed to everything
the node publishes (pose, sonar_pointcloud2, sonar/range_0..15, battery_voltage, motors_state,
/diagnostics, map). The windows start once that subscriber has received every per-SIP topic
(DDS discovery done, the point cloud and the ranges really published). Added figures: the
messages received per topic and per window, the pose's delay (receive wall time minus its
stamp, i.e. the bridge's queue, the message building and DDS) and what the node dropped
(health's ``ros_dropped``).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p2dx_benchmarks.fleet_bench import free_port
from p2dx_benchmarks.latency_bench import LatencyLog, TimedServer
from p2dx_benchmarks.machine_floor import machine_floor
from p2dx_benchmarks.stats import percentile
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions

__all__ = ["ServeBenchOptions", "run_serve_bench", "service_process", "ros_subscriber_process",
           "ROS_TOPICS", "WINDOWS"]

#: the measured windows, in the order they run
WINDOWS = ("idle", "teleop", "navigate", "preempt")

_TARGETS = {"p99_ms": 2.0, "compute_p99_us": 500.0}

#: the service's mode in each window (the preempt window navigates too)
_MODE_OF_WINDOW = {"preempt": "navigate"}

#: what the ROS 2 subscriber listens to besides sonar/range_N (names under the namespace, but
#: /diagnostics); ``map`` is published only with a map, which the benchmark's service has not
ROS_TOPICS = ("pose", "sonar_pointcloud2", "battery_voltage", "motors_state", "/diagnostics",
              "map")


@dataclass(frozen=True, slots=True)
class ServeBenchOptions:
    """Window lengths (host seconds at 10 Hz), the world and the goals (mm, odometry frame)."""

    navigate_s: float = 30.0
    idle_s: float = 10.0
    teleop_s: float = 10.0
    world: str = "office"
    # the navigate window (the targets'): the office mission, as the loop benchmark drives it
    goals_mm: tuple[tuple[float, float], ...] = ((12000.0, 5000.0),)
    # the preempt window: goals up and down the corridor, each preempting the last 0.5 m
    # before its end (U-turns: the turn guard checks most cycles)
    preempt_s: float = 20.0
    preempt_goals_mm: tuple[tuple[float, float], ...] = ((6000.0, 0.0), (1000.0, 0.0))
    preempt_m: float = 0.5  # the next goal is sent when the active one is this close (m)
    teleop_mm_s: float = 300.0  # along the office corridor, under the sonar limiter
    floor_samples: int = 100  # paced samples of the machine-floor work after the session
    robot: str = "serve-bench"
    connect_timeout_s: float = 30.0
    ros2: bool = False  # also a ROS 2 node, with an rclpy subscriber to everything it publishes
    ros_domain: int = 60  # the node's and the subscriber's ROS_DOMAIN_ID
    ros_namespace: str = "/RosAria"
    discovery_timeout_s: float = 30.0  # until the subscriber has every per-SIP topic


def service_process(port: str, zenoh_port: int, runs_dir: str, robot: str, stop: Any,
                    results: Any, ros: tuple[int, str] | None = None) -> None:
    """The service with its Zenoh telemetry and inputs, as `p2dx serve` wires them
    (ZenohSide), until ``stop`` is set; then its compute samples, tagged with the time and
    the mode, and its counters go on ``results``. With ``ros`` (domain id, namespace) it is
    also the ROS 2 node of ``p2dx serve --ros2``, wired as there."""
    from fusion_runtime.config import Config
    from fusion_runtime.service.service import RobotService
    from fusion_runtime.service.zenoh_side import ZenohSide
    from p2dx_bridge.params import params_for

    cfg = Config()
    cfg = cfg.model_copy(update={
        "robot": cfg.robot.model_copy(update={"name": robot}),
        "telemetry": cfg.telemetry.model_copy(update={
            "enabled": True, "listen": (f"tcp/127.0.0.1:{zenoh_port}",)}),
    })
    zside = ZenohSide(cfg)
    lines: list[str] = []
    tagged: list[tuple[float, str, float]] = []
    bridge: Any = None
    try:
        if ros is not None:
            from fusion_runtime.ros2.bridge import RosBridge

            params = params_for(cfg.robot.subtype or "p2dx")
            bridge = RosBridge(cfg.robot.name, params.sonar_poses,
                               min_range_mm=params.sonar_min_range_mm,
                               max_range_mm=params.sonar_max_range_mm,
                               namespace=ros[1], domain_id=ros[0],
                               reply_timeout_s=cfg.service.reply_timeout_s,
                               queue_size=cfg.telemetry.queue_size,
                               inbox_size=cfg.telemetry.queue_size, log=lines.append)
            bridge.start()
        listeners: list[Any] = [zside.telemetry] + ([bridge] if bridge is not None else [])
        service = RobotService(port, cfg, runs_dir=Path(runs_dir), listeners=listeners,
                               sources=[bridge] if bridge is not None else [],
                               telemetry=zside.telemetry, ros=bridge, log=lines.append)
        zside.attach(service)
        service.on_compute = lambda mode, s: tagged.append((time.monotonic(), mode, s))

        def stop_when_asked() -> None:
            stop.wait()
            service.stop()

        threading.Thread(target=stop_when_asked, name="bench-stop", daemon=True).start()
        service.run()
        ros_counters = None
        if bridge is not None:
            bridge.close()
            ros_counters = {"dropped": int(bridge.dropped), "published": int(bridge.published),
                            "publish_errors": int(bridge.publish_errors),
                            "rejected": bridge.rejected}
        results.put({"compute": tagged, "cycles": service.cycles,
                     "telemetry_dropped": int(zside.telemetry.dropped),
                     "rejected_inputs": int(zside.interface.rejected_total),
                     "ros": ros_counters, "log": lines[-20:]})
    finally:
        if bridge is not None:
            bridge.close()  # idempotent
        zside.close()


def ros_subscriber_process(domain: int, namespace: str, ranges: int, first_pose: Any,
                           all_seen: Any, stop: Any, results: Any) -> None:
    """An rclpy node on ``domain`` subscribed to everything the service's node publishes
    (:data:`ROS_TOPICS` and ``sonar/range_0..ranges-1``), until ``stop`` is set. Sets
    ``first_pose`` at the first pose and ``all_seen`` once every topic published per SIP, the
    latched motors_state and /diagnostics have each arrived once; then puts on ``results``,
    per topic, the host monotonic times of the messages and, for pose, the delay of each
    (receive wall time minus its stamp, s)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import PointCloud2, Range
    from std_msgs.msg import Bool, Float64

    ns = namespace.rstrip("/")
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    times: dict[str, list[float]] = {}
    pose_delay: list[tuple[float, float]] = []
    t_start = time.monotonic()
    t_first_pose = math.nan
    t_all = math.nan
    want = {"pose", "sonar_pointcloud2", "battery_voltage", "motors_state", "/diagnostics",
            *(f"sonar/range_{i}" for i in range(ranges))}

    def counter(name: str) -> Any:
        got = times.setdefault(name, [])

        def take(msg: Any) -> None:
            nonlocal t_first_pose, t_all
            now = time.monotonic()
            got.append(now)
            if name == "pose":
                st = msg.header.stamp
                pose_delay.append((now, time.time() - (st.sec + st.nanosec * 1e-9)))
                if not first_pose.is_set():
                    t_first_pose = now - t_start
                    first_pose.set()
            if math.isnan(t_all) and all(times.get(k) for k in want):
                t_all = now - t_start
                all_seen.set()
        return take

    context = rclpy.Context()
    rclpy.init(args=["serve-bench-subscriber"], context=context, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("serve_bench_subscriber", context=context,
                             start_parameter_services=False)
    try:
        node.create_subscription(Odometry, f"{ns}/pose", counter("pose"), 10)
        node.create_subscription(PointCloud2, f"{ns}/sonar_pointcloud2",
                                 counter("sonar_pointcloud2"), 10)
        node.create_subscription(Float64, f"{ns}/battery_voltage", counter("battery_voltage"),
                                 10)
        node.create_subscription(Bool, f"{ns}/motors_state", counter("motors_state"), latched)
        node.create_subscription(DiagnosticArray, "/diagnostics", counter("/diagnostics"), 10)
        node.create_subscription(OccupancyGrid, f"{ns}/map", counter("map"), latched)
        for i in range(ranges):
            node.create_subscription(Range, f"{ns}/sonar/range_{i}",
                                     counter(f"sonar/range_{i}"), 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        results.put({"times": times, "pose_delay": pose_delay,
                     "first_pose_s": t_first_pose, "all_seen_s": t_all,
                     "missing": sorted(k for k in want if not times.get(k))})
    finally:
        node.destroy_node()
        if context.ok():
            context.shutdown()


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


def _ros_window(w: _Window, sub: dict[str, Any]) -> dict[str, Any]:
    """The ROS messages the subscriber received within the window, per topic, and the
    pose's delay (ms)."""
    counts = {k: sum(1 for t in ts if w.t0 <= t < w.t1) for k, ts in sub["times"].items()}
    delay = [d * 1e3 for t, d in sub["pose_delay"] if w.t0 <= t < w.t1]
    return {"received": counts, "pose_delay": _spread(delay, "ms")}


def _window_figures(w: _Window, compute: list[tuple[float, str, float]]) -> dict[str, Any]:
    lat_ms = [x / 1e6 for x in w.log1.latencies_ns[len(w.log0.latencies_ns):]]
    inside = [(mode, s) for t, mode, s in compute if w.t0 <= t < w.t1]
    mode_of_window = _MODE_OF_WINDOW.get(w.name, w.name)
    mine = [s * 1e6 for mode, s in inside if mode == mode_of_window]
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
                 preempt_m: float, name: str = "navigate") -> dict[str, Any]:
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
        self.end(name)
        self.robot.cancel()
        time.sleep(0.3)  # the last results arrive
        outcomes = Counter(h.result.outcome for h in handles if h.result is not None)
        return {"sent": len(handles), "outcomes": dict(outcomes)}


def _stop_process(proc: Any) -> None:
    proc.join(10)
    if proc.is_alive():
        proc.terminate()
        proc.join(5)


def _ros_ranges() -> int:
    """The sonar discs of the service's robot (one sonar/range_N topic each)."""
    from fusion_runtime.config import Config
    from p2dx_bridge.params import params_for

    return len(params_for(Config().robot.subtype or "p2dx").sonar_poses)


def _ros_figures(opts: ServeBenchOptions, sub: dict[str, Any], ros: dict[str, Any],
                 health: dict[str, Any], windows: dict[str, Any], ranges: int,
                 wait_s: float) -> dict[str, Any]:
    """The ROS side of a session: what the subscriber received, what the node dropped."""
    received = {k: len(v) for k, v in sub["times"].items()}
    rng = [received.get(f"sonar/range_{i}", 0) for i in range(ranges)]
    return {
        "domain": opts.ros_domain, "namespace": opts.ros_namespace,
        "received": received,
        "received_total": sum(received.values()),
        "ranges_min_max": [min(rng), max(rng)] if rng else [0, 0],
        "windows": {name: w["ros"] for name, w in windows.items()},
        "first_pose_s": sub["first_pose_s"], "all_seen_s": sub["all_seen_s"],
        "discovery_wait_s": wait_s,
        "missing_at_end": sub["missing"],
        "ros_dropped": int(ros["dropped"]),
        "health_ros_dropped": health.get("ros_dropped"),
        "published": int(ros["published"]),
        "publish_errors": int(ros["publish_errors"]),
        "rejected": ros["rejected"],
    }


def run_serve_bench(opts: ServeBenchOptions) -> dict[str, Any]:
    """Emulator and client here (real time), the service in a spawned process (and with
    ``opts.ros2`` the ROS 2 subscriber in another); figures in ms and µs, the navigate
    window's at the top level as in the ``loop`` benchmark.

    Raises RuntimeError when the service never commanded the robot or reported nothing, or
    (ROS 2) when no pose reached the subscriber.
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
    sub_report: dict[str, Any] | None = None
    robot: Any = None
    ros_proc: Any = None
    ranges = _ros_ranges() if opts.ros2 else 0
    ros_stop, ros_results = ctx.Event(), ctx.Queue()
    first_pose, all_seen = ctx.Event(), ctx.Event()
    wait_s = math.nan
    with tempfile.TemporaryDirectory(prefix="p2dx-serve-bench-") as tmp:
        ros_arg = (opts.ros_domain, opts.ros_namespace) if opts.ros2 else None
        proc = ctx.Process(target=service_process,
                           args=(server.pty_path, zport, tmp, opts.robot, stop, results,
                                 ros_arg))
        proc.start()
        try:
            if opts.ros2:
                ros_proc = ctx.Process(target=ros_subscriber_process,
                                       args=(opts.ros_domain, opts.ros_namespace, ranges,
                                             first_pose, all_seen, ros_stop, ros_results))
                ros_proc.start()
            deadline = time.monotonic() + opts.connect_timeout_s
            robot = _connect(opts.robot, f"tcp/127.0.0.1:{zport}", deadline)
            listener = _Listener(opts.robot)
            sub = robot.session.declare_subscriber(keys.key_for(opts.robot, "**"), listener)
            if not listener.wait_mode("idle", max(0.0, deadline - time.monotonic())):
                raise RuntimeError(f"serve bench: no state from the service on {server.pty_path}")
            if opts.ros2:
                t_wait = time.monotonic()
                if not first_pose.wait(opts.discovery_timeout_s):
                    raise RuntimeError("serve bench: no ROS 2 pose reached the subscriber "
                                       f"within {opts.discovery_timeout_s:g} s")
                all_seen.wait(max(0.0, opts.discovery_timeout_s - (time.monotonic() - t_wait)))
                wait_s = time.monotonic() - t_wait
            time.sleep(1.0)  # settle after the connect
            bench = _Session(server, robot, listener)
            bench.idle(opts.idle_s)
            bench.teleop(opts.teleop_s, opts.teleop_mm_s)
            goals = bench.navigate(opts.navigate_s, opts.goals_mm, opts.preempt_m)
            if opts.preempt_s > 0:
                goals["preempt"] = bench.navigate(opts.preempt_s, opts.preempt_goals_mm,
                                                  opts.preempt_m, name="preempt")
            health = dict(listener.health)
            received = listener.snapshot()
            sub.undeclare()
            if ros_proc is not None:
                ros_stop.set()
                try:
                    sub_report = ros_results.get(timeout=20.0)
                except queue.Empty:
                    raise RuntimeError("serve bench: the ROS 2 subscriber reported "
                                       "nothing") from None
            stop.set()
            try:
                report = results.get(timeout=20.0)
            except queue.Empty:
                raise RuntimeError("serve bench: the service reported nothing") from None
        finally:
            ros_stop.set()
            stop.set()
            if robot is not None:
                robot.close()
            if ros_proc is not None:
                _stop_process(ros_proc)
            _stop_process(proc)
            server.stop()
            th.join(5)
            server.close()
    assert report is not None
    if not server.snapshot().first_command_ns:
        raise RuntimeError("serve bench: the service sent no command")
    windows = {w.name: _window_figures(w, report["compute"]) for w in bench.windows}
    if sub_report is not None:
        for w in bench.windows:
            windows[w.name]["ros"] = _ros_window(w, sub_report)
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
        "health": {k: health.get(k) for k in ("cycle_p50_us", "cycle_p99_us", "cycles",
                                               "ros_dropped")},
        "listeners": "Zenoh telemetry + service inputs + run folders + client on p2dx/<robot>/**"
                     + (" + ROS 2 node + rclpy subscriber to all its topics" if opts.ros2
                        else ""),
        "targets": dict(_TARGETS),
        "targets_met": {"p99_ms": nav["latency"]["p99_ms"] <= _TARGETS["p99_ms"],
                        "compute_p99_us": nav["compute"]["p99_us"] <= _TARGETS["compute_p99_us"]},
        "floor": machine_floor(opts.floor_samples),
    }
    if sub_report is not None:
        out["ros2"] = _ros_figures(opts, sub_report, report["ros"], health, windows, ranges,
                                   wait_s)
    return out


if __name__ == "__main__":
    import sys

    print(json.dumps(run_serve_bench(ServeBenchOptions(navigate_s=5, idle_s=2, teleop_s=2,
                                                       floor_samples=10,
                                                       ros2="--ros2" in sys.argv[1:])),
                     indent=1))
