"""`p2dx serve` when the link goes: it reconnects and keeps its frame, stops on SIGTERM, and
keeps trying when no robot is there. Real processes on a pty and loopback."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path
from typing import Any

from tests.support.emulated import free_port, wait_for
from tests.support.service import (
    ServedRobot,
    client_session,
    served_robot,
    start_serve,
    stop_process,
    truth_rows,
)

FLAKY_LINK = ("--close-after", "6", "--reopen-after", "1")


def _health_links(r: ServedRobot) -> list[str]:
    with r._lock:
        return [h["link"] for h in r.received["health"]]


def _lost_then_connected(r: ServedRobot) -> bool:
    links = _health_links(r)
    if "lost" not in links:
        return False
    return "connected" in links[links.index("lost"):]


def _truth_displacement(rows: list[dict[str, Any]]) -> tuple[float, float]:
    """The last truth pose in the frame of the first (mm): what the service's odometry frame
    should show."""
    a, b = rows[0], rows[-1]
    dx, dy = b["x_mm"] - a["x_mm"], b["y_mm"] - a["y_mm"]
    c, s = math.cos(a["th_rad"]), math.sin(a["th_rad"])
    return c * dx + s * dy, -s * dx + c * dy


def _at_rest(rows: list[dict[str, Any]], n: int = 10) -> bool:
    tail = rows[-n:]
    return (math.hypot(tail[-1]["x_mm"] - tail[0]["x_mm"], tail[-1]["y_mm"] - tail[0]["y_mm"])
            < 2.0)


def _rest_pose(r: ServedRobot) -> dict[str, Any]:
    """The status pose once the robot is idle, connected and its pose has settled."""
    prev: dict[str, Any] | None = None
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        st = r.wait_status(lambda s: s["link"] == "connected" and s["mode"] == "idle"
                           and s["x_mm"] is not None, timeout_s=30.0)
        if prev is not None and math.hypot(st["x_mm"] - prev["x_mm"],
                                           st["y_mm"] - prev["y_mm"]) < 1.0:
            return st
        prev = st
        time.sleep(0.3)
    raise AssertionError("the pose never settled")


def test_idle_reconnect_keeps_the_frame(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FLAKY_LINK,
                      subscribe=("nav/result", "health")) as r:
        before = r.query("status", {})
        r.wait_status(lambda s: s["link"] == "lost", timeout_s=15.0)
        st = r.wait_status(lambda s: s["link"] == "connected"
                           and s["counters"]["reconnects"] >= 1, timeout_s=15.0)
        assert r.serve.poll() is None
        rest = _rest_pose(r)
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)
        rows = truth_rows(r.truth)
        tx, ty = _truth_displacement(rows)
        ex = (rest["x_mm"] - before["x_mm"]) - tx
        ey = (rest["y_mm"] - before["y_mm"]) - ty
        print(f"idle reconnect: pose error {math.hypot(ex, ey):.1f} mm "
              f"(reconnects {st['counters']['reconnects']})")
        assert math.hypot(ex, ey) < 50.0
        # health said so too: "lost", then "connected" again
        assert _lost_then_connected(r), _health_links(r)


def test_reconnect_while_moving_keeps_the_frame(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FLAKY_LINK,
                      subscribe=("nav/result", "health")) as r:
        start = r.query("status", {})
        assert abs(start["x_mm"]) < 1.0 and abs(start["y_mm"]) < 1.0, start
        g = r.query("nav/goal", {"x": 6.0, "y": 0.0})
        assert g["accepted"], g
        res = r.wait_result(g["goal_id"], timeout_s=20.0)
        assert res["outcome"] == "link_lost", res
        moved_before_loss = res["x_mm"]
        assert moved_before_loss > 500.0, res  # it was driving when the link went
        st = r.wait_status(lambda s: s["link"] == "connected"
                           and s["counters"]["reconnects"] >= 1, timeout_s=15.0)
        assert st["unobserved_mm"] > 0.0, st
        # a goal right after the reconnect (the next close is 6 s after the OPEN)
        gx, gy = st["x_mm"] / 1000.0 + 0.6, st["y_mm"] / 1000.0 + 0.3
        g2 = r.query("nav/goal", {"x": gx, "y": gy})
        assert g2["accepted"], g2
        res2 = r.wait_result(g2["goal_id"], timeout_s=20.0)
        assert res2["outcome"] == "goal", res2
        rest = _rest_pose(r)
        assert r.serve.poll() is None
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)
        rows = truth_rows(r.truth)
        tx, ty = _truth_displacement(rows)
        print("moving reconnect: last truth rows", rows[-3:], "rest status", rest["x_mm"],
              rest["y_mm"], "goal", gx, gy)
        assert _at_rest(rows, n=3)
        print("moving reconnect: result after the reconnect", res2["x_mm"], res2["y_mm"],
              "reconnects", rest["counters"]["reconnects"])
        pose_err = math.hypot(rest["x_mm"] - tx, rest["y_mm"] - ty)
        goal_err = math.hypot(gx * 1000.0 - tx, gy * 1000.0 - ty)
        print(f"moving reconnect: driven {moved_before_loss:.0f} mm before the loss; "
              f"service pose vs truth {pose_err:.1f} mm; goal after reconnect by truth "
              f"{goal_err:.1f} mm off; unobserved bound {st['unobserved_mm']:.0f} mm")
        assert pose_err < 50.0
        assert goal_err < 250.0
        assert _lost_then_connected(r), _health_links(r)


def test_sigterm_ends_the_goal_and_stops_the_robot(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2"),
                      subscribe=("nav/result", "nav/feedback")) as r:
        g = r.query("nav/goal", {"x": 6.0, "y": 0.0})
        assert g["accepted"], g
        assert wait_for(lambda: any(f["distance_remaining_m"] < 5.0
                                    for f in list(r.received["nav/feedback"])), timeout=20.0)
        code, _, err = stop_process(r.serve, signal.SIGTERM)
        assert code == 0, err
        last = err.strip().splitlines()[-1]
        assert "robot stopped" in last, err
        res = r.wait_result(g["goal_id"], timeout_s=5.0)
        assert res["outcome"] == "interrupted", res
        # the emulator writes truth only while a session is open: open one more (a second
        # service, no goal) to see where the robot stands after the CLOSE
        again = start_serve(r.link, free_port(), r.runs.with_name("runs-again"), r.robot)
        time.sleep(4.0)
        assert stop_process(again)[0] == 0
        stop_process(r.sim)
        rows = truth_rows(r.truth)
        gaps = [k for k in range(1, len(rows)) if rows[k]["t"] - rows[k - 1]["t"] > 0.5]
        assert gaps, "no second session in the truth"
        at_close = gaps[-1]
        assert rows[at_close - 1]["x_mm"] - rows[0]["x_mm"] > 500.0  # it had been driving
        after = rows[at_close:]
        assert _at_rest(after, n=len(after)), after[:3]
        # and it stopped soon after the CLOSE: within a braking distance
        assert after[-1]["x_mm"] - rows[at_close - 1]["x_mm"] < 300.0


def test_serve_keeps_trying_without_a_robot(tmp_path: Path) -> None:
    zport = free_port()
    serve = start_serve(tmp_path / "no-such-robot", zport, tmp_path / "runs", "ghost")
    try:
        session = client_session(zport)
        r = ServedRobot("ghost", serve, serve, tmp_path / "no-such-robot", tmp_path / "t",
                        tmp_path / "runs", zport, session)
        try:
            r.subscribe("health")
            first = r.wait_status(lambda s: s["link"] == "lost", timeout_s=10.0)
            time.sleep(5.0)
            assert serve.poll() is None
            later = r.query("status", {})
            assert later["link"] == "lost"
            assert later["x_mm"] is None
            assert later["counters"]["link_tries"] > first["counters"]["link_tries"] >= 1, \
                (first["counters"], later["counters"])
            reply = r.query("nav/goal", {"x": 1.0, "y": 0.0})
            assert reply["accepted"] is False
            assert reply["reason"].startswith("link lost"), reply
            with r._lock:
                health = list(r.received["health"])
        finally:
            r.close()
        code, _, err = stop_process(serve)
        assert code == 0, err
        lines = [ln for ln in err.splitlines() if "connect try" in ln]
        assert len(lines) >= later["counters"]["link_tries"], err
        for k, line in enumerate(lines, start=1):
            assert f"connect try {k} " in line and "no-such-robot" in line, line
        # health, published about once a second, says the same
        assert health and all(h["link"] == "lost" for h in health), health
        tries = [h["link_tries"] for h in health]
        assert tries == sorted(tries) and tries[-1] > tries[0], tries
    finally:
        stop_process(serve)
