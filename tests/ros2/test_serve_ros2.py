"""`p2dx serve --ros2` seen by a real rclpy client in another process (tests/ros2/ros_client.py)
while the emulator runs on a pty: pose, cmd_vel, the deadman, motors, goals, the names.

Every test has its own ROS_DOMAIN_ID (passed as --ros-domain and in the client's environment),
so runs do not see each other. DDS discovery takes up to about 2 s: the client waits for the
match before it sends. Without rclpy these tests fail (the client cannot start), never skip.
"""

from __future__ import annotations

import base64
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.support.emulated import wait_for
from tests.support.service import ServedRobot, served_robot, stop_process, truth_rows

CLIENT = Path(__file__).with_name("ros_client.py")
_DOMAIN = 40  # + k: one domain per test


class RosClient:
    """tests/ros2/ros_client.py SCENARIO in a process of its own; its JSON lines collected."""

    def __init__(self, domain: int, scenario: str, *args: str) -> None:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        self.proc = subprocess.Popen([sys.executable, str(CLIENT), scenario, *args], env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.events: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            with self._lock:
                self.events.append(event)

    def event(self, name: str, timeout_s: float = 30.0) -> dict[str, Any]:
        """The first event ``name``; AssertionError (with the client's stderr) if none came."""
        found: list[dict[str, Any]] = []

        def seen() -> bool:
            with self._lock:
                found[:] = [e for e in self.events if e["event"] in (name, "error")]
            return bool(found) or self.proc.poll() is not None

        wait_for(seen, timeout=timeout_s, step=0.02)
        if not found:
            time.sleep(0.2)  # the last lines of a process that just ended
            with self._lock:
                found[:] = [e for e in self.events if e["event"] in (name, "error")]
        if not found or found[0]["event"] == "error":
            err = ""
            if self.proc.poll() is not None and self.proc.stderr is not None:
                err = self.proc.stderr.read()
            raise AssertionError(f"client: no {name!r}: {found[:1]} {err[-2000:]}")
        return found[0]

    def all(self, name: str) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.events if e["event"] == name]

    def finish(self, timeout_s: float = 30.0) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


@contextmanager
def ros_served(tmp: Path, domain: int, sim_args: tuple[str, ...] = (),
               serve_args: tuple[str, ...] = (), subscribe: tuple[str, ...] = ("nav/result",)
               ) -> Iterator[ServedRobot]:
    with served_robot(tmp, "open_room", sim_args=sim_args,
                      serve_args=("--ros2", "--ros-domain", str(domain), *serve_args),
                      subscribe=subscribe) as r:
        yield r


def _wait_state(box: deque[dict[str, Any]], pred: Any, timeout_s: float) -> dict[str, Any]:
    found: list[dict[str, Any]] = []

    def seen() -> bool:
        try:
            last = box[-1]
        except IndexError:
            return False
        if pred(last):
            found.append(last)
        return bool(found)

    if not wait_for(seen, timeout=timeout_s, step=0.01):
        raise AssertionError(f"state never matched in {timeout_s} s; last {box[-1] if box else None}")
    return found[0]


def test_pose_at_10_hz_in_si_agrees_with_the_zenoh_state(tmp_path: Path) -> None:
    domain = _DOMAIN + 1
    with ros_served(tmp_path, domain, subscribe=("nav/result", "state")) as r:
        states = r.received["state"]
        stop = threading.Event()

        def drive() -> None:  # move over Zenoh, so that pose, v and w are not all zero
            while not stop.is_set():
                r.put("cmd_vel", {"v_mm_s": 200.0, "w_deg_s": 15.0})
                stop.wait(0.1)

        driver = threading.Thread(target=drive, daemon=True)
        driver.start()
        try:
            client = RosClient(domain, "pose", "4")
            got = client.event("poses", timeout_s=35.0)
            assert client.finish() == 0
        finally:
            stop.set()
            driver.join(5.0)
        zenoh_states = list(states)
    samples = got["samples"]
    assert got["frames"] == [["odom", "base_link"]]
    cov = got["covariance"]
    assert [cov[i * 7] for i in range(6)] == [0.01, 0.01, 1e6, 1e6, 1e6, 0.03]
    span = samples[-1][0] - samples[0][0]
    rate = (len(samples) - 1) / span
    stamp_rate = (len(samples) - 1) / (samples[-1][1] - samples[0][1])
    print(f"pose: {len(samples)} messages in {span:.2f} s: {rate:.2f} Hz received, "
          f"{stamp_rate:.2f} Hz by the stamps")
    assert 9.0 <= rate <= 11.0, rate
    assert 9.0 <= stamp_rate <= 11.0, stamp_rate
    # every pose is a state the service published on Zenoh, in metres and radians
    by_pose = {(round(s["x_mm"], 6), round(s["y_mm"], 6)): s for s in zenoh_states}
    matched = 0
    moving = 0
    for _, _, x, y, yaw, vx, wz in samples:
        s = by_pose.get((round(x * 1000.0, 6), round(y * 1000.0, 6)))
        if s is None:
            continue
        matched += 1
        assert abs(math.remainder(yaw - s["th_rad"], 2 * math.pi)) < 1e-9, (yaw, s)
        assert abs(vx - s["v_mm_s"] / 1000.0) < 1e-9, (vx, s)
        assert abs(wz - math.radians(s["w_deg_s"])) < 1e-9, (wz, s)
        moving += vx > 0.1
    assert matched >= 0.95 * len(samples), (matched, len(samples))
    assert moving >= len(samples) // 2, moving


def test_cmd_vel_drives_the_robot_0_6_m_by_the_truth(tmp_path: Path) -> None:
    domain = _DOMAIN + 2
    with ros_served(tmp_path, domain) as r:
        client = RosClient(domain, "cmd_vel", "0.3", "2.0")
        client.event("matched", timeout_s=25.0)
        sent = client.event("sent", timeout_s=10.0)
        assert client.finish() == 0
        time.sleep(1.0)  # the braking
        status = r.query("status", {})
        assert status["counters"]["teleop_commands"] >= 15, status["counters"]
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)  # the truth file is complete once the emulator has stopped
        rows = truth_rows(r.truth)
    moved = math.hypot(rows[-1]["x_mm"] - rows[0]["x_mm"], rows[-1]["y_mm"] - rows[0]["y_mm"])
    print(f"cmd_vel 0.3 m/s for 2 s ({sent['count']} messages): {moved / 1000.0:.3f} m by the "
          "truth")
    assert 450.0 <= moved <= 750.0, moved
    assert abs(rows[-1]["y_mm"] - rows[0]["y_mm"]) < 50.0


def test_killing_the_ros_client_stops_the_robot_within_the_deadman(tmp_path: Path) -> None:
    domain = _DOMAIN + 3
    with ros_served(tmp_path, domain, subscribe=("nav/result", "state")) as r:
        state = r.received["state"]
        client = RosClient(domain, "stream", "0.3")
        try:
            client.event("streaming", timeout_s=25.0)
            _wait_state(state, lambda s: s["v_mm_s"] > 200.0 and s["mode"] == "teleop", 15.0)
            client.proc.send_signal(signal.SIGKILL)
            killed = time.monotonic()
        finally:
            client.kill()
        # the deadman (teleop.timeout_s 0.5 s) then braking from 0.3 m/s at 300 mm/s² (1 s)
        budget = 0.5 + 1.0 + 1.5
        _wait_state(state, lambda s: abs(s["v_mm_s"]) < 1.0 and s["mode"] == "idle", budget)
        took = time.monotonic() - killed
        idle = _wait_state(state, lambda s: s["mode"] == "idle", 1.0)
        print(f"stopped {took:.2f} s after SIGKILL (budget {budget:.1f} s)")
        status = r.wait_status(lambda s: s["counters"]["deadman_stops"] >= 1, timeout_s=5.0)
        assert status["mode"] == "idle", idle
        time.sleep(0.5)
        assert abs(state[-1]["v_mm_s"]) < 1.0 and state[-1]["mode"] == "idle", state[-1]


def test_set_motors_changes_the_latched_motors_state(tmp_path: Path) -> None:
    domain = _DOMAIN + 4
    with ros_served(tmp_path, domain) as r:
        client = RosClient(domain, "set_motors", "false", "true")
        client.event("done", timeout_s=40.0)
        assert client.finish() == 0
        calls = client.all("set_motors")
        late = client.all("late_motors_state")
        assert [c["success"] for c in calls] == [True, True], calls
        assert [c["message"] for c in calls] == ["motors off", "motors on"], calls
        # a subscriber that joined after each change got the last value (transient local)
        assert [(e["data"], e["value"]) for e in late] == [(False, False), (True, True)], late
        assert r.query("status", {})["motors_enabled"] is True
        cancel = RosClient(domain, "cancel")
        answer = cancel.event("cancel_goal", timeout_s=30.0)
        assert cancel.finish() == 0
        assert answer["success"] is False and answer["message"] == "no active goal", answer


def test_set_motors_with_the_motors_fault_answers_the_reason(tmp_path: Path) -> None:
    domain = _DOMAIN + 5
    with ros_served(tmp_path, domain, sim_args=("--motors-off-at", "1")) as r:
        r.wait_status(lambda s: s["motors_enabled"] is False, timeout_s=15.0)
        client = RosClient(domain, "set_motors", "true")
        answer = client.event("set_motors", timeout_s=40.0)
        assert client.finish() == 0
    print(f"set_motors true refused after {answer['took_s']:.2f} s: {answer['message']}")
    assert answer["success"] is False, answer
    assert "e-stop" in answer["message"] and "MOTORS" in answer["message"], answer


def test_goal_pose_reaches_the_point_and_its_result_is_on_zenoh(tmp_path: Path) -> None:
    domain = _DOMAIN + 6
    with ros_served(tmp_path, domain, sim_args=("--speed", "2"),
                    subscribe=("nav/result", "grid")) as r:
        client = RosClient(domain, "goal", "1.2", "0.4", "0", "odom", "grid")
        client.event("goal_sent", timeout_s=25.0)
        grid = client.event("grid", timeout_s=30.0)
        assert client.finish() == 0
        box = r.received["nav/result"]
        assert wait_for(lambda: bool(box), timeout=30.0, step=0.05), "no nav/result"
        result = box[0]
        zgrids = list(r.received["grid"])
        code, _, err = stop_process(r.serve)
        assert code == 0, err
    print(f"goal_pose result: {result['outcome']} at ({result['x_mm']:.0f}, "
          f"{result['y_mm']:.0f}) mm")
    assert result["outcome"] == "goal", result
    assert math.hypot(result["x_mm"] - 1200.0, result["y_mm"] - 400.0) < 250.0, result
    assert "/goal_pose (1.200, 0.400) m" in err and "accepted" in err, err
    # the goal's sonar grid, on ROS's map (in odom: the service has no map) and on Zenoh
    print(f"sonar grid on map: {grid['width']} x {grid['height']}, {grid['occupied']} occupied, "
          f"{grid['free']} free, {grid['unknown']} unknown")
    assert grid["frame"] == "odom" and grid["occupied"] > 0 and grid["free"] > 0, grid
    assert grid["unknown"] > 0, grid
    assert zgrids and all(g["frame"] == "odometry" and g["resolution_mm"] == 100.0
                          for g in zgrids), zgrids[:1]
    assert len(base64.b64decode(zgrids[-1]["cells"])) == zgrids[-1]["width"] * zgrids[-1]["height"]


def test_initialpose_moves_the_localized_pose_and_its_covariance(tmp_path: Path) -> None:
    # serve localizes on open_room's map; RViz's 2D Pose Estimate a metre from the truth (a
    # room without landmarks nearby, so the particles stay where they are told)
    domain = _DOMAIN + 8
    with ros_served(tmp_path, domain, serve_args=("--map", "open_room")) as r:
        client = RosClient(domain, "initialpose", "2.5", "3.0", "45")
        there = client.event("pose_there", timeout_s=40.0)
        assert client.finish() == 0
        code, _, err = stop_process(r.serve)
        assert code == 0, err
    assert math.hypot(there["x"] - 2.5, there["y"] - 3.0) < 0.3, there
    # the localization's covariance, not the nominal 0.01 m^2 of dead reckoning
    assert 0.0 < there["cov_xx"] < 1.0 and there["cov_xx"] != 0.01, there
    assert "/initialpose (2.500, 3.000) m, 45.0 deg: localization starts again there" in err


def test_the_topics_and_services_have_rosaria_names(tmp_path: Path) -> None:
    domain = _DOMAIN + 7
    with ros_served(tmp_path, domain, serve_args=("--map", "open_room"),
                    subscribe=("nav/result", "health")) as r:
        client = RosClient(domain, "observe", "15")
        seen = client.event("observed", timeout_s=40.0)
        assert client.finish() == 0
        health = r.received["health"]
        assert wait_for(lambda: bool(health), timeout=5.0)
        assert health[-1]["ros_dropped"] == 0, health[-1]
    ns = "/RosAria/"
    topics = set(seen["topics"])
    want = {ns + t for t in ("pose", "sonar_pointcloud2", "battery_voltage", "motors_state",
                             "map", "cmd_vel")} | {f"{ns}sonar/range_{i}" for i in range(16)}
    assert want | {"/diagnostics", "/goal_pose", "/initialpose"} <= topics, sorted(topics)
    services = set(seen["services"])
    assert {ns + s for s in ("enable_motors", "disable_motors", "set_motors",
                             "cancel_goal")} <= services, sorted(services)
    firsts = seen["firsts"]
    assert firsts["battery_voltage"] > 11.0
    cloud = firsts["sonar_pointcloud2"]
    assert cloud["frame"] == "base_link" and cloud["fields"] == ["x", "y", "z"]
    assert cloud["width"] >= 1 and cloud["point_step"] == 12
    rng = firsts["range_3"]
    assert rng["frame"] == "sonar_3" and rng["type"] == 0
    assert abs(rng["fov"] - math.radians(30.0)) < 1e-6
    assert abs(rng["min"] - 0.1) < 1e-6 and abs(rng["max"] - 5.0) < 1e-6
    assert rng["range"] == math.inf or 0.1 <= rng["range"] <= 5.0
    grid = firsts["map"]
    assert grid["frame"] == "map" and abs(grid["resolution"] - 0.05) < 1e-6
    assert grid["occupied"] > 100, grid
    diag = {d["name"]: d for d in firsts["diagnostics"]}
    assert set(diag) == {"p2dx: link", "p2dx: SIP rate", "p2dx: battery", "p2dx: wheels",
                         "p2dx: loop"}
    assert diag["p2dx: link"]["level"] == 0 and diag["p2dx: battery"]["level"] == 0
