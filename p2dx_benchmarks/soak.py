"""Soak: `p2dx serve` for many simulated hours under recurring faults, driven by a seeded
client. Figures only; nothing here passes or fails.

    python -m p2dx_benchmarks.soak --sim-hours 24 --map /path/to/AMROffice.map
    python -m p2dx_benchmarks.soak --sim-hours 4 --seed 2 --json --out /tmp/soak
    python -m p2dx_benchmarks.soak --sim-hours 0.05 --map office --session-s 60   # a smoke

The emulator runs in lockstep (`p2dx sim --lockstep`: simulated time runs as fast as the
service answers) on a pty, and `p2dx serve --map MAP` (own loopback port, ``--runs
OUT/runs``) serves it. The client in this process (p2dx_client) sends random goals (places of
the map, points of its free space), cancels some, preempts some, streams teleop bursts, and
counts every reply and result. A second thread watches the service's process (RSS, threads,
descriptors at every simulated hour of health ``t``; whether it exited).

Sessions: `p2dx sim` fires its close, MOTORS-button and jam faults once per emulator run
(sim_device/session.py, sim_device/emulator.py), so the soak starts a new `p2dx sim` for
every session: when the session's close fault (``--close-after SESSION``) removes the link,
the emulator is stopped and the next one starts on the same link path, at the pose the
last one's ground truth ended at and with the battery drained by the time so far. Every
session therefore has the same faults at the same session times (see :class:`Faults`).

Times: ``t`` is the service's time (the robot clock since the first connect, from health);
``wall`` is this process's monotonic clock.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Faults", "SimSessions", "HealthTap", "ProcSample", "Tally", "SoakOptions",
           "run_soak", "format_report", "main"]

P2DX = str(Path(sys.executable).with_name("p2dx"))
_POLL_S = 0.05  # the watcher's period (wall s)
_CLEARANCE_MM = 650.0  # a random X,Y goal keeps this far from every line of the map
_OFFSET_MM = 1500.0  # a goal near a place lies within this of it (each axis)
_GOAL_ID = re.compile(r"\b[0-9a-f]{6}-\d+\b")


# --------------------------------------------------------------------------- the faults
@dataclass(frozen=True, slots=True)
class Faults:
    """The faults of every session, in session seconds (simulated s after the OPEN).

    A session lasts ``session_s`` and ends with the emulator's close fault; the next
    emulator opens the link again (the service reconnects). Within a session the MOTORS
    button goes off at a third of it and on ``motors_off_s`` later, and the wheels jam at
    two thirds of it for ``jam_s``. ``corrupt`` is the byte flip rate both ways; the battery
    starts at ``battery_v0`` and drops ``battery_drop_v_h`` volts per simulated hour.
    """

    session_s: float = 1800.0
    reopen_s: float = 5.0
    corrupt: float = 1e-4
    battery_v0: float = 13.0
    battery_drop_v_h: float = 0.1

    @property
    def motors_off_at_s(self) -> float:
        return round(self.session_s / 3.0, 1)

    @property
    def motors_off_s(self) -> float:
        return round(min(30.0, self.session_s / 10.0), 1)

    @property
    def jam_at_s(self) -> float:
        return round(2.0 * self.session_s / 3.0, 1)

    @property
    def jam_s(self) -> float:
        return round(min(15.0, self.session_s / 20.0), 1)

    def battery_at(self, t_s: float) -> float:
        """The battery (V) after ``t_s`` simulated seconds."""
        return self.battery_v0 - self.battery_drop_v_h * t_s / 3600.0

    def sim_args(self, battery_v: float) -> list[str]:
        """The `p2dx sim` fault options of one session starting at ``battery_v`` volts."""
        return ["--corrupt", f"{self.corrupt:g}", "--close-after", f"{self.session_s:g}",
                "--reopen-after", f"{self.reopen_s:g}",
                "--motors-off-at", f"{self.motors_off_at_s:g}",
                "--motors-on-at", f"{self.motors_off_at_s + self.motors_off_s:g}",
                "--jam-at", f"{self.jam_at_s:g}", "--jam-for", f"{self.jam_s:g}",
                "--battery", f"{battery_v:.4f},{self.battery_drop_v_h:g}"]

    def describe(self) -> dict[str, Any]:
        return {"session_s": self.session_s, "reopen_s": self.reopen_s, "corrupt": self.corrupt,
                "motors_off_at_s": self.motors_off_at_s, "motors_off_s": self.motors_off_s,
                "jam_at_s": self.jam_at_s, "jam_s": self.jam_s,
                "battery_v0": self.battery_v0, "battery_drop_v_h": self.battery_drop_v_h}


# --------------------------------------------------------------------------- the emulator
def _last_truth(path: Path) -> dict[str, Any] | None:
    """The last complete row of a truth file (None if there is none)."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and "x_mm" in row:
            return row
    return None


class SimSessions:
    """One `p2dx sim --lockstep` process per session on the link ``work/sim.link``.

    :meth:`poll` (the watcher's thread) notices the close fault (the link is gone) or an
    emulator that ended, and starts the next session where the last one left the robot.
    """

    def __init__(self, work: Path, world: str, seed: int, faults: Faults,
                 pose: tuple[float, float, float]) -> None:
        self.work = work
        self.world = world
        self.seed = seed
        self.faults = faults
        self.link = work / "sim.link"
        self.truth = work / "sim-truth.jsonl"
        self.log_path = work / "sim.log"
        self.pose = pose  # mm, mm, rad: where the next session starts
        self.elapsed_s = 0.0  # simulated s of the ended sessions
        self.sessions = 0
        self.exit_codes: list[int] = []
        self.unexpected_ends = 0  # emulators that ended before their close fault
        self.collisions = 0  # the emulators' own count (the body touched a wall)
        self.ends: list[tuple[float, float, float]] = []  # the true pose each session ended at
        self.proc: subprocess.Popen[bytes] | None = None
        self._lock = threading.Lock()

    def _command(self) -> list[str]:
        x, y, th = self.pose
        return [P2DX, "sim", "--world", self.world, "--model", "p3dx", "--lockstep",
                "--seed", str(self.seed + self.sessions), "--link", str(self.link),
                "--truth", str(self.truth),
                f"--pose={x / 1000.0:.4f},{y / 1000.0:.4f},{math.degrees(th):.3f}",
                *self.faults.sim_args(self.faults.battery_at(self.elapsed_s))]

    def start(self, timeout_s: float = 30.0) -> None:
        """Start the next session's emulator; returns once its link exists."""
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen(self._command(), stdout=log, stderr=subprocess.STDOUT)
        self.sessions += 1
        deadline = time.monotonic() + timeout_s
        while not os.path.lexists(self.link):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"p2dx sim made no link (see {self.log_path})")
            time.sleep(0.02)

    def _end(self) -> None:
        """Stop this session's emulator and take the pose and time it ended at."""
        assert self.proc is not None
        self.exit_codes.append(_stop(self.proc, 10.0))
        row = _last_truth(self.truth)
        if row is not None:
            self.pose = (float(row["x_mm"]), float(row["y_mm"]), float(row["th_rad"]))
            self.elapsed_s += float(row["t"])
            self.collisions += int(row.get("collisions", 0))
            self.ends.append(self.pose)
        self.proc = None

    def poll(self) -> bool:
        """Start the next session if this one ended; True when it did."""
        with self._lock:
            if self.proc is None:
                return False
            ended = self.proc.poll() is not None
            if not ended and os.path.lexists(self.link):
                return False
            if ended:
                self.unexpected_ends += 1
            self._end()
            self.start()
            return True

    def stop(self) -> None:
        with self._lock:
            if self.proc is not None:
                self._end()


def _stop(proc: subprocess.Popen[bytes], timeout_s: float) -> int:
    """SIGTERM ``proc`` and wait (SIGKILL past ``timeout_s``); its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


# --------------------------------------------------------------------------- watching
class HealthTap:
    """The newest ``p2dx/<robot>/health`` payload (a subscriber on the client's session)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.last: dict[str, Any] = {}

    def take(self, sample: Any) -> None:
        try:
            body = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.last = body

    @property
    def t(self) -> float:
        with self._lock:
            return float(self.last.get("t", 0.0))

    @property
    def link(self) -> str:
        with self._lock:
            return str(self.last.get("link", ""))


@dataclass(slots=True)
class ProcSample:
    """The service's process at service time ``t_s``: RSS (MB), threads, open descriptors."""

    t_s: float
    rss_mb: float
    threads: int
    fds: int


def proc_sample(pid: int, t_s: float) -> ProcSample | None:
    """VmRSS and Threads of /proc/PID/status and the entries of /proc/PID/fd (None if gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="ascii")
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    rss_kb = float(fields.get("VmRSS", "0 kB").split()[0])
    return ProcSample(t_s, rss_kb / 1024.0, int(fields.get("Threads", "0").strip()), fds)


class Watcher:
    """A thread: replaces ended emulator sessions, samples the service every ``every_s``
    simulated seconds, and notes when the service's process exits."""

    def __init__(self, serve: subprocess.Popen[bytes], sims: SimSessions, health: HealthTap,
                 every_s: float = 3600.0, say: Callable[[str], None] | None = None) -> None:
        self.say = say or (lambda line: None)
        self.serve = serve
        self.sims = sims
        self.health = health
        self.every_s = every_s
        self.samples: list[ProcSample] = []
        self.service_exits: list[int] = []
        self.errors: list[str] = []
        self._next = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-watcher", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def sample(self) -> None:
        s = proc_sample(self.serve.pid, self.health.t)
        if s is not None:
            self.samples.append(s)
            self.say(f"soak: {s.t_s / 3600.0:.2f} simulated h: RSS {s.rss_mb:.1f} MB, "
                     f"{s.threads} threads, {s.fds} fds; {self.sims.sessions} sessions")

    def _run(self) -> None:
        while not self._stop.wait(_POLL_S):
            code = self.serve.poll()
            if code is not None:
                self.service_exits.append(code)
                return
            try:
                self.sims.poll()
            except RuntimeError as exc:
                self.errors.append(str(exc))
                return
            if self.health.t >= self._next:
                self.sample()
                self._next = (math.floor(self.health.t / self.every_s) + 1) * self.every_s

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(30.0)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()


# --------------------------------------------------------------------------- the client
@dataclass(slots=True)
class Tally:
    """What the client sent and what came back."""

    sent: int = 0
    named: int = 0
    xy: int = 0
    accepted: int = 0
    refused: Counter[str] = field(default_factory=Counter)
    unanswered: int = 0  # goals whose reply never came (NoReply)
    outcomes: Counter[str] = field(default_factory=Counter)
    no_result: list[str] = field(default_factory=list)
    cancels: int = 0
    cancel_replies: Counter[str] = field(default_factory=Counter)
    preempts_asked: int = 0
    preempted_replies: int = 0  # replies that name a goal this one preempted
    teleop_bursts: int = 0
    errors: Counter[str] = field(default_factory=Counter)


def _reason_kind(reason: str) -> str:
    """A reason's kind: the service's words up to the first colon, goal ids left out."""
    head = _GOAL_ID.sub("<id>", reason.split(":", 1)[0].strip())
    return head[:60] or "?"


def free_points(world: Any, rng: random.Random, n: int = 400,
                clearance_mm: float = _CLEARANCE_MM) -> list[tuple[float, float]]:
    """Up to ``n`` points (mm) of the map's bounding box at least ``clearance_mm`` from every
    line (some may lie outside the building: the service refuses those as unreachable)."""
    x0, y0, x1, y1 = world.bounds
    out: list[tuple[float, float]] = []
    for _ in range(40):
        pts = np.array([[rng.uniform(x0, x1), rng.uniform(y0, y1)] for _ in range(4 * n)])
        ok = world.clearance(pts) >= clearance_mm
        out += [(float(x), float(y)) for x, y in pts[ok]]
        if len(out) >= n:
            break
    return out[:n]


class SoakClient:
    """The seeded client: one random action after another until the service's time reaches
    ``until_t``. Every accepted goal's result is awaited (``result_timeout_s`` wall s)."""

    def __init__(self, robot: Any, health: HealthTap, world: Any, rng: random.Random,
                 result_timeout_s: float = 120.0) -> None:
        self.robot = robot
        self.health = health
        self.world = world
        self.rng = rng
        self.result_timeout_s = result_timeout_s
        self.places = sorted({p.name for p in world.places if p.name and p.kind != "RobotHome"})
        self.anchors = [(p.x_mm, p.y_mm) for p in world.places if p.name]
        self.points = free_points(world, rng)
        self.tally = Tally()
        self._pending: dict[str, tuple[Any, float]] = {}  # goal id: (handle, wall sent)

    # -- choices
    def _target(self) -> str | tuple[float, float]:
        rng = self.rng
        if self.places and rng.random() < 0.5:
            self.tally.named += 1
            return rng.choice(self.places)
        self.tally.xy += 1
        if self.anchors and rng.random() < 0.5:
            ax, ay = rng.choice(self.anchors)
            for _ in range(20):
                x, y = ax + rng.uniform(-_OFFSET_MM, _OFFSET_MM), ay + rng.uniform(-_OFFSET_MM,
                                                                                 _OFFSET_MM)
                if float(self.world.clearance(np.array([[x, y]]))[0]) >= _CLEARANCE_MM:
                    return (x / 1000.0, y / 1000.0)
            return (ax / 1000.0, ay / 1000.0)
        x, y = rng.choice(self.points) if self.points else (0.0, 0.0)
        return (x / 1000.0, y / 1000.0)

    def wait_sim(self, dt_s: float, wall_cap_s: float = 5.0) -> None:
        """Until the service's time advanced ``dt_s`` (or ``wall_cap_s`` wall s passed)."""
        t_end = self.health.t + dt_s
        deadline = time.monotonic() + wall_cap_s
        while self.health.t < t_end and time.monotonic() < deadline:
            time.sleep(0.005)

    # -- actions
    def send_goal(self) -> Any | None:
        """One goal; its handle when accepted, else None (the refusal is counted)."""
        from p2dx_client import NoReply, Refused
        from p2dx_client.errors import ClientError

        target = self._target()
        self.tally.sent += 1
        try:
            handle = self.robot.goto(target)
        except Refused as exc:
            self.tally.refused[_reason_kind(exc.reason)] += 1
            return None
        except NoReply:
            self.tally.unanswered += 1
            return None
        except ClientError as exc:
            self.tally.errors[type(exc).__name__] += 1
            return None
        self.tally.accepted += 1
        if handle.reply.preempted:
            self.tally.preempted_replies += 1
        self._pending[handle.goal_id] = (handle, time.monotonic())
        return handle

    def teleop_burst(self) -> None:
        """Stream random speeds for 2-8 simulated seconds, then stop."""
        rng = self.rng
        self.tally.teleop_bursts += 1
        self.robot.teleop(rng.uniform(-300.0, 500.0), rng.uniform(-60.0, 60.0))
        self.wait_sim(rng.uniform(2.0, 8.0), wall_cap_s=2.0)
        self.robot.teleop_stop()

    def cancel(self, handle: Any) -> None:
        from p2dx_client.errors import ClientError

        self.tally.cancels += 1
        try:
            reply = self.robot.cancel(handle.goal_id)
        except ClientError as exc:
            self.tally.errors[f"cancel {type(exc).__name__}"] += 1
            return
        self.tally.cancel_replies["canceled" if reply.canceled else
                                  _reason_kind(reply.reason or "nothing")] += 1

    def await_result(self, goal_id: str) -> None:
        """Wait for one goal's result (what is left of its wall timeout)."""
        from p2dx_client.errors import ClientError

        handle, sent = self._pending[goal_id]
        left = max(0.5, self.result_timeout_s - (time.monotonic() - sent))
        try:
            result = handle.wait(timeout_s=left)
        except ClientError:  # NoReply at the timeout, Refused unknown_goal
            del self._pending[goal_id]
            handle.close()
            self.tally.no_result.append(goal_id)
            return
        del self._pending[goal_id]
        self.tally.outcomes[result.outcome] += 1

    def sweep(self) -> None:
        """Take the results that came for goals not waited on; give up on overdue ones."""
        now = time.monotonic()
        for goal_id, (handle, sent) in list(self._pending.items()):
            if handle.done or now - sent > self.result_timeout_s:
                self.await_result(goal_id)

    def run(self, until_t: float, stop: Callable[[], bool]) -> None:
        """Actions until the service's time reaches ``until_t`` (or ``stop()``); then every
        pending goal's result is awaited."""
        rng = self.rng
        force_goal = False
        while self.health.t < until_t and not stop():
            self.sweep()
            if not force_goal and rng.random() < 0.10:
                self.teleop_burst()
                continue
            if force_goal:
                self.tally.preempts_asked += 1
            force_goal = False
            handle = self.send_goal()
            if handle is None:
                self.wait_sim(5.0, wall_cap_s=0.2)  # refused (link down, motors off): not a spin
                continue
            fate = rng.random()
            if fate < 0.10:
                self.wait_sim(rng.uniform(1.0, 30.0))
                self.cancel(handle)
                self.await_result(handle.goal_id)
            elif fate < 0.20:
                self.wait_sim(rng.uniform(1.0, 30.0))
                force_goal = True  # the next goal preempts this one
            else:
                self.await_result(handle.goal_id)
        if self.robot.teleop_streaming:
            self.robot.teleop_stop()
        for goal_id in list(self._pending):
            self.await_result(goal_id)


# --------------------------------------------------------------------------- the run
@dataclass(frozen=True, slots=True)
class SoakOptions:
    """What to soak: the map (file or built-in name), simulated hours, seed, faults, where
    the logs and run folders go (None: a temporary folder, removed afterwards)."""

    map: str
    sim_hours: float = 24.0
    seed: int = 1
    faults: Faults = Faults()
    out: Path | None = None
    start: str | None = None  # serve --start (default Dock when the map has one)
    robot: str = "soak"
    result_timeout_s: float = 120.0
    sample_every_s: float = 3600.0
    say: Callable[[str], None] | None = None  # progress lines (stderr in main)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _open_robot(name: str, port: int, timeout_s: float = 30.0) -> Any:
    from p2dx_client import Robot
    from p2dx_client.errors import ClientError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return Robot(name, connect=[f"tcp/127.0.0.1:{port}"])
        except ClientError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _wait_connected(health: HealthTap, serve: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while health.link != "connected":
        if serve.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("p2dx serve did not connect to the emulator "
                               f"(exit {serve.poll()}, see serve.log)")
        time.sleep(0.05)


def run_soak(opts: SoakOptions) -> dict[str, Any]:
    """The soak; the report (see :func:`format_report`)."""
    if opts.out is not None:
        opts.out.mkdir(parents=True, exist_ok=True)
        return _run_in(opts, opts.out)
    with tempfile.TemporaryDirectory(prefix="p2dx-soak-") as tmp:
        return _run_in(opts, Path(tmp))


def _run_in(opts: SoakOptions, work: Path) -> dict[str, Any]:
    from fusion_runtime.map_mission import load_map_world, place_pose

    world = load_map_world(opts.map)
    start = opts.start
    if start is None and any(p.kind == "Dock" for p in world.places):
        start = next(p.name or "Dock" for p in world.places if p.kind == "Dock")
    pose, _ = place_pose(world, start)
    rng = random.Random(opts.seed)
    wall0 = time.monotonic()
    sims = SimSessions(work, opts.map, opts.seed, opts.faults, pose)
    sims.start()
    port = _free_port()
    serve_cmd = [P2DX, "serve", "--port", str(sims.link), "--robot", opts.robot, "--map",
                 opts.map, "--listen", f"tcp/127.0.0.1:{port}", "--runs", str(work / "runs")]
    if start is not None:
        serve_cmd += ["--start", start]
    with (work / "serve.log").open("ab") as log:
        serve = subprocess.Popen(serve_cmd, stdout=log, stderr=subprocess.STDOUT)
    health = HealthTap()
    robot = None
    watcher = Watcher(serve, sims, health, opts.sample_every_s, opts.say)
    status: dict[str, Any] = {}
    try:
        robot = _open_robot(opts.robot, port)
        sub = robot.session.declare_subscriber(robot.key("health"), health.take)
        _wait_connected(health, serve, 60.0)
        watcher.start()
        client = SoakClient(robot, health, world, rng, opts.result_timeout_s)
        client.run(opts.sim_hours * 3600.0, lambda: not watcher.alive)
        status = _status(robot)
        watcher.stop()
        watcher.sample()
        sub.undeclare()
    finally:
        watcher.stop()
        if robot is not None:
            robot.close()
        exit_code = _stop(serve, 30.0)
        sims.stop()
    wall = time.monotonic() - wall0
    drift = _drift_at_reconnects(work / "runs" / "events.jsonl", sims.ends)
    return _report(opts, client.tally, watcher, sims, status, exit_code, wall, health.t, drift)


def _drift_at_reconnects(events: Path, ends: Sequence[tuple[float, float, float]]
                         ) -> list[dict[str, float]]:
    """At every reconnect: how far the service's pose (the ``connected`` event's origin, in
    the map frame) was from where the last emulator left the robot (its truth)."""
    origins: list[list[float]] = []
    try:
        for line in events.read_text(encoding="utf-8").splitlines():
            row = json.loads(line)
            if row.get("event") == "connected" and row.get("reconnect"):
                origins.append(row["origin"])
    except (OSError, ValueError):
        return []
    out = []
    for (ox, oy, oth), (tx, ty, tth) in zip(origins, ends, strict=False):
        dth = math.degrees(math.atan2(math.sin(oth - tth), math.cos(oth - tth)))
        out.append({"mm": math.hypot(ox - tx, oy - ty), "deg": abs(dth)})
    return out


def _status(robot: Any) -> dict[str, Any]:
    from p2dx_client.errors import ClientError

    try:
        return dict(robot.status().model_dump())
    except ClientError as exc:
        return {"error": str(exc)}


# --------------------------------------------------------------------------- the report
def _slope_mb_per_h(samples: Sequence[ProcSample]) -> float | None:
    """RSS growth (MB per simulated hour): least squares over the samples after hour 1."""
    pts = [(s.t_s / 3600.0, s.rss_mb) for s in samples if s.t_s >= 3600.0 - 1e-6]
    if len(pts) < 2 or pts[-1][0] - pts[0][0] < 0.5:
        return None
    xs, ys = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    return float(np.polyfit(xs, ys, 1)[0])


#: what a count may rise by and still be flat: the service's query pool and Zenoh start
#: threads for a while, and an active goal holds its run folder's four files open
THREADS_ALLOWANCE = 2
FDS_ALLOWANCE = 5


def _flat(values: Sequence[int], allowance: int) -> bool | None:
    """No growth: the largest of the second half exceeds the largest of the first by at most
    ``allowance`` (None with fewer than two values)."""
    if len(values) < 2:
        return None
    half = len(values) // 2
    return max(values[half:]) <= max(values[:half]) + allowance


def _report(opts: SoakOptions, tally: Tally, watcher: Watcher, sims: SimSessions,
            status: dict[str, Any], exit_code: int, wall_s: float, t_s: float,
            drift: Sequence[dict[str, float]]) -> dict[str, Any]:
    samples = watcher.samples
    later = [s for s in samples if s.t_s >= 3600.0 - 1e-6] or samples
    counters = status.get("counters", {})
    return {
        "map": opts.map, "seed": opts.seed, "sim_hours_asked": opts.sim_hours,
        "sim_hours": t_s / 3600.0, "wall_s": wall_s,
        "sim_s_per_wall_s": t_s / wall_s if wall_s > 0 else None,
        "faults": opts.faults.describe(),
        "samples": [asdict(s) for s in samples],
        "goals": {
            "sent": tally.sent, "named": tally.named, "xy": tally.xy,
            "accepted": tally.accepted, "refused": sum(tally.refused.values()),
            "refused_by_reason": dict(tally.refused), "unanswered": tally.unanswered,
            "results_by_outcome": dict(tally.outcomes),
            "results": sum(tally.outcomes.values()),
            "no_result": len(tally.no_result), "no_result_ids": tally.no_result,
            "cancels": tally.cancels, "cancel_replies": dict(tally.cancel_replies),
            "preempts_asked": tally.preempts_asked, "preempted_replies": tally.preempted_replies,
            "teleop_bursts": tally.teleop_bursts, "client_errors": dict(tally.errors),
        },
        "service": {
            "exits_during_run": len(watcher.service_exits),
            "exit_codes_during_run": watcher.service_exits,
            "exit_code_at_sigterm": exit_code,
            "reconnects": counters.get("reconnects"), "connects": counters.get("connects"),
            "counters": counters, "status_error": status.get("error"),
        },
        "emulator": {"sessions": sims.sessions, "exit_codes": dict(Counter(sims.exit_codes)),
                     "ended_before_close": sims.unexpected_ends, "collisions": sims.collisions,
                     "watcher_errors": watcher.errors},
        "pose_drift_at_reconnect": {
            "n": len(drift), "max_mm": max((d["mm"] for d in drift), default=None),
            "last_mm": drift[-1]["mm"] if drift else None,
            "max_deg": max((d["deg"] for d in drift), default=None),
            "last_deg": drift[-1]["deg"] if drift else None,
            "per_reconnect": [{"mm": round(d["mm"]), "deg": round(d["deg"], 1)} for d in drift]},
        "rss_growth_mb_per_h": _slope_mb_per_h(samples),
        "rss_target_mb_per_h": 5.0,
        "threads_flat": _flat([s.threads for s in later], THREADS_ALLOWANCE),
        "fds_flat": _flat([s.fds for s in later], FDS_ALLOWANCE),
        "threads_range": [min(s.threads for s in later), max(s.threads for s in later)]
        if later else None,
        "fds_range": [min(s.fds for s in later), max(s.fds for s in later)] if later else None,
        "out": str(opts.out) if opts.out is not None else None,
    }


def _yes(flag: bool | None) -> str:
    return "n/a" if flag is None else ("yes" if flag else "NO")


def _num(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _counts(c: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items(), key=lambda kv: -kv[1])) or "none"


def format_report(r: dict[str, Any]) -> str:
    """The per-hour table and the totals, as Markdown."""
    f, g, s, d = r["faults"], r["goals"], r["service"], r["pose_drift_at_reconnect"]
    lines = [f"soak: {Path(r['map']).name}, seed {r['seed']}: {r['sim_hours']:.2f} simulated h "
             f"in {r['wall_s']:.0f} s wall ({r['sim_s_per_wall_s'] or 0:.0f} simulated s per "
             "wall s)",
             f"faults per {f['session_s']:g} s session: close at its end (reopen "
             f"{f['reopen_s']:g} s), motors off at {f['motors_off_at_s']:g} s for "
             f"{f['motors_off_s']:g} s, jam at {f['jam_at_s']:g} s for {f['jam_s']:g} s; "
             f"corrupt {f['corrupt']:g}; battery {f['battery_v0']:g} V - "
             f"{f['battery_drop_v_h']:g} V/h",
             "", "| sim h | RSS MB | threads | fds |", "|---|---|---|---|"]
    for p in r["samples"]:
        lines.append(f"| {p['t_s'] / 3600.0:.2f} | {p['rss_mb']:.1f} | {p['threads']} | "
                     f"{p['fds']} |")
    growth = r["rss_growth_mb_per_h"]
    lines += [
        "",
        f"goals: sent {g['sent']} ({g['named']} places, {g['xy']} X,Y), accepted "
        f"{g['accepted']}, refused {g['refused']}, unanswered {g['unanswered']}",
        f"refused by reason: {_counts(g['refused_by_reason'])}",
        f"results by outcome: {_counts(g['results_by_outcome'])} ({g['results']} in all)",
        f"goals with no result: {g['no_result']}",
        f"cancels {g['cancels']} ({_counts(g['cancel_replies'])}); preempts asked "
        f"{g['preempts_asked']}, replies naming a preempted goal {g['preempted_replies']}; "
        f"teleop bursts {g['teleop_bursts']}",
        f"service exits during the run: {s['exits_during_run']}; exit code at SIGTERM: "
        f"{s['exit_code_at_sigterm']}",
        f"reconnects: {s['reconnects']} (connects {s['connects']}); emulator sessions "
        f"{r['emulator']['sessions']}, collisions {r['emulator']['collisions']} (emulator's, "
        "ended sessions)",
        f"pose drift at reconnects (service vs truth, n {d['n']}): max "
        f"{_num(d['max_mm'], '.0f')} mm / {_num(d['max_deg'], '.1f')} deg, last "
        f"{_num(d['last_mm'], '.0f')} mm / {_num(d['last_deg'], '.1f')} deg",
        "RSS growth after the first hour: "
        + (f"{growth:.2f} MB per simulated hour" if growth is not None else "n/a (under 1.5 h)")
        + f" (target <= {r['rss_target_mb_per_h']:g}); threads flat {_yes(r['threads_flat'])} "
        f"({r['threads_range']}); fds flat {_yes(r['fds_flat'])} ({r['fds_range']})",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``--sim-hours H [--map FILE] [--seed N] [--json] [--out DIR]``."""
    p = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.soak",
                                description="p2dx serve for many simulated hours under faults")
    p.add_argument("--sim-hours", type=float, default=24.0, help="service time to run (h)")
    p.add_argument("--map", help="a .map file or a built-in world (default "
                                 "$P2DX_AMROFFICE_MAP)")
    p.add_argument("--start", help="serve --start (default the map's Dock, if it has one)")
    p.add_argument("--seed", type=int, default=1, help="seeds the client and the emulators")
    p.add_argument("--session-s", type=float, default=1800.0,
                   help="session length (simulated s): the link closes at its end, and the "
                        "other faults are placed within it")
    p.add_argument("--corrupt", type=float, default=1e-4, help="byte flip rate, both ways")
    p.add_argument("--result-timeout", type=float, default=120.0,
                   help="wall s an accepted goal's result may take")
    p.add_argument("--out", metavar="DIR", help="keep logs, run folders and events here")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    map_name = args.map or os.environ.get("P2DX_AMROFFICE_MAP")
    if not map_name:
        p.error("no map: give --map FILE (AMRISim's AMROffice.map, or a built-in world name) "
                "or set $P2DX_AMROFFICE_MAP")
    from p2dx_maps.worlds import WORLDS

    if map_name not in WORLDS and not Path(map_name).is_file():
        p.error(f"--map {map_name}: map file not found")
    if not args.sim_hours > 0 or not args.session_s > 0:
        p.error("--sim-hours and --session-s must be > 0")
    opts = SoakOptions(map=map_name, sim_hours=args.sim_hours, seed=args.seed,
                       faults=Faults(session_s=args.session_s, corrupt=args.corrupt),
                       out=Path(args.out) if args.out else None, start=args.start,
                       result_timeout_s=args.result_timeout,
                       say=lambda line: print(line, file=sys.stderr, flush=True))
    report = run_soak(opts)
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
