"""`p2dx serve`'s teleop against the emulator: the sonar limiter, the deadman, teleop over a
goal and bad ``cmd_vel`` inputs. Every process is real; the emulator's truth is the judge."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.support.emulated import wait_for
from tests.support.service import ServedRobot, served_robot, stop_process, truth_rows

_TIMEOUT_S = 0.5  # teleop.timeout_s (the default configuration)


@contextmanager
def streaming(r: ServedRobot, v_mm_s: float, w_deg_s: float = 0.0, hz: float = 10.0
              ) -> Iterator[None]:
    """Put ``cmd_vel`` at ``hz`` from a thread while the block runs."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            r.put("cmd_vel", {"v_mm_s": v_mm_s, "w_deg_s": w_deg_s})
            stop.wait(1.0 / hz)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5.0)


def _latest(box: deque[dict[str, Any]]) -> dict[str, Any] | None:
    try:
        return box[-1]
    except IndexError:
        return None


def _wait_state(box: deque[dict[str, Any]], pred: Any, timeout_s: float) -> dict[str, Any]:
    found: list[dict[str, Any]] = []

    def seen() -> bool:
        last = _latest(box)
        if last is not None and pred(last):
            found.append(last)
            return True
        return False

    if not wait_for(seen, timeout=timeout_s, step=0.02):
        raise AssertionError(f"state never matched within {timeout_s} s; last {_latest(box)}")
    return found[0]


def test_teleop_at_a_wall_stops_short_of_it(tmp_path: Path) -> None:
    # open_room: walls at x = -1 m and x = 9 m; start at x = 5 m facing +x, 4 m from the wall
    wall_x = 9000.0
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "3", "--pose", "5,0,0"),
                      subscribe=("nav/result", "state")) as r:
        state = r.received["state"]
        with streaming(r, 600.0):
            _wait_state(state, lambda s: s["v_mm_s"] > 300.0, timeout_s=15.0)
            # then it slows down and holds still before the wall (still streaming 600 mm/s)
            moved = _wait_state(state, lambda s: s["v_mm_s"] < 1.0 and s["mode"] == "teleop",
                                timeout_s=30.0)
            time.sleep(0.5)  # keep pushing: the limiter must hold it
            last = _latest(state)
            assert last is not None and abs(last["v_mm_s"]) < 1.0, last
            status = r.query("status", {})
        assert status["counters"]["teleop_limited"] > 0, status["counters"]
        assert status["counters"]["teleop_commands"] > 0
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)
        rows = truth_rows(r.truth)
    assert rows, "no truth rows"
    # clearance_mm is null while no wall is near (beyond the emulator's look-out)
    near = [row["clearance_mm"] for row in rows if row["clearance_mm"] is not None]
    assert near, "the robot never came near the wall"
    least = min(near)
    final = rows[-1]
    print(f"least clearance {least:.0f} mm; final x {final['x_mm']:.0f} mm "
          f"(odometry x at the stop {moved['x_mm']:.0f} mm)")
    assert all(row["collisions"] == 0 for row in rows), rows[-1]
    assert not any(row["in_contact"] for row in rows)
    assert least > 0.0
    # it drove most of the 4 m: the centre ended within 1 m of the wall, and it is not moving
    assert wall_x - final["x_mm"] < 1000.0, final
    assert final["x_mm"] - rows[0]["x_mm"] > 2500.0, (rows[0], final)
    assert abs(final["th_rad"]) < math.radians(10.0)


_CLIENT = textwrap.dedent("""
    import json, sys, time
    import zenoh
    port, key = int(sys.argv[1]), sys.argv[2]
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(cfg)
    print("streaming", flush=True)
    body = json.dumps({"v_mm_s": 300.0, "w_deg_s": 0.0}).encode()
    while True:
        session.put(key, body)
        time.sleep(0.1)
""")


def test_deadman_stops_after_the_client_is_killed(tmp_path: Path) -> None:
    speed = 2.0
    with served_robot(tmp_path, "open_room", sim_args=("--speed", str(speed)),
                      subscribe=("nav/result", "state")) as r:
        state = r.received["state"]
        client = subprocess.Popen([sys.executable, "-c", _CLIENT, str(r.zenoh_port),
                                   r.key("cmd_vel")], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        try:
            _wait_state(state, lambda s: s["v_mm_s"] > 200.0 and s["mode"] == "teleop",
                        timeout_s=20.0)
            client.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            client.wait(timeout=5.0)
        finally:
            stop_process(client, signal.SIGKILL)
        # the deadman (0.5 s host) then the controller's deceleration (300 mm/s² robot time
        # at --speed 2: about 1 s robot, 0.5 s wall) and a generous slack
        budget = _TIMEOUT_S + 300.0 / 300.0 / speed + 2.0
        stopped = _wait_state(state, lambda s: abs(s["v_mm_s"]) < 1.0 and s["mode"] == "idle",
                              timeout_s=budget)
        took = time.monotonic() - killed
        print(f"stopped {took:.2f} s after SIGKILL (budget {budget:.1f} s): {stopped}")
        status = r.wait_status(lambda s: s["counters"]["deadman_stops"] >= 1, timeout_s=5.0)
        assert status["mode"] == "idle"
        # it stays stopped
        time.sleep(0.5)
        last = _latest(state)
        assert last is not None and abs(last["v_mm_s"]) < 1.0 and last["mode"] == "idle", last


def test_teleop_input_cancels_a_goal(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2"),
                      subscribe=("nav/result", "state")) as r:
        goal = r.query("nav/goal", {"x": 3, "y": 0})
        assert goal["accepted"], goal
        r.wait_status(lambda s: s["mode"] == "navigate", timeout_s=5.0)
        time.sleep(0.3)
        with streaming(r, 0.0):
            result = r.wait_result(goal["goal_id"], timeout_s=10.0)
            status = r.wait_status(lambda s: s["mode"] == "teleop", timeout_s=5.0)
            assert status["active_goal"] is None
        assert result["outcome"] == "canceled", result
        assert "teleop" in result["message"], result
        assert status["counters"]["outcomes"].get("canceled") == 1, status["counters"]


def test_bad_cmd_vel_is_counted_and_never_moves_the_robot(tmp_path: Path) -> None:
    bad = [
        b"not json",
        b'{"v_mm_s": NaN, "w_deg_s": 0}',
        b'{"v_mm_s": 300, "w_deg_s": 0, "speed": 1}',
        b'{"v_mm_s": 2500, "w_deg_s": 0}',
        json.dumps({"v_mm_s": 300}).encode(),  # w_deg_s missing
    ]
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2"),
                      subscribe=("nav/result", "state")) as r:
        state = r.received["state"]
        before = r.query("status", {})["counters"]["rejected_inputs"]
        rounds = 5
        for _ in range(rounds):
            for body in bad:
                r.put("cmd_vel", body)
            time.sleep(0.1)
        want = before + rounds * len(bad)
        status = r.wait_status(lambda s: s["counters"]["rejected_inputs"] >= want, timeout_s=5.0)
        assert status["counters"]["rejected_inputs"] == want, status["counters"]
        assert status["counters"]["teleop_commands"] == 0
        assert status["mode"] == "idle"
        time.sleep(0.5)
        assert state, "no state publication"
        assert all(abs(s["v_mm_s"]) < 1.0 and s["mode"] == "idle" for s in state)
        assert r.query("status", {})["link"] == "connected"  # still alive
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)
        rows = truth_rows(r.truth)
    assert rows
    moved = math.hypot(rows[-1]["x_mm"] - rows[0]["x_mm"], rows[-1]["y_mm"] - rows[0]["y_mm"])
    assert moved < 5.0, (rows[0], rows[-1])
