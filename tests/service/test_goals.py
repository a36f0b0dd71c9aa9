"""`p2dx serve`'s goals against the emulator: preemption, cancel, feedback, places, run
folders. Every test drives real processes (emulator on a pty, service, Zenoh client)."""

from __future__ import annotations

import json
import subprocess
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from tests.support.emulated import wait_for
from tests.support.service import P2DX, QueryError, ServedRobot, served_robot

FAST = ("--speed", "3")


def _wait_feedback(r: ServedRobot, goal_id: str, n: int = 3, timeout_s: float = 20.0
                   ) -> list[dict[str, Any]]:
    """At least ``n`` feedback samples of ``goal_id`` (r subscribed nav/feedback)."""
    box = r.received["nav/feedback"]

    def mine() -> list[dict[str, Any]]:
        with r._lock:
            return [f for f in box if f["goal_id"] == goal_id]

    assert wait_for(lambda: len(mine()) >= n, timeout=timeout_s, step=0.05), \
        f"fewer than {n} feedback samples of {goal_id} within {timeout_s} s"
    return mine()


def _results_by_goal(r: ServedRobot) -> Counter[str]:
    with r._lock:
        return Counter(res["goal_id"] for res in r.received["nav/result"])


def test_a_new_goal_preempts_the_active_one(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FAST,
                      subscribe=("nav/result", "nav/feedback")) as r:
        a = r.query("nav/goal", {"x": 6.0, "y": 0.0})
        assert a["accepted"], a
        assert a["preempted"] is None
        _wait_feedback(r, a["goal_id"])
        b = r.query("nav/goal", {"x": 1.0, "y": 0.5})
        assert b["accepted"], b
        assert b["preempted"] == a["goal_id"]
        res_a = r.wait_result(a["goal_id"], timeout_s=10.0)
        assert res_a["outcome"] == "preempted", res_a
        res_b = r.wait_result(b["goal_id"], timeout_s=60.0)
        assert res_b["outcome"] == "goal", res_b
        time.sleep(1.0)  # a duplicate publication would have arrived by now
        counts = _results_by_goal(r)
        assert counts == Counter({a["goal_id"]: 1, b["goal_id"]: 1}), counts


def test_cancel_stops_the_robot_and_reports_why_not(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FAST,
                      subscribe=("nav/result", "nav/feedback")) as r:
        g = r.query("nav/goal", {"x": 5.0, "y": 0.0})
        assert g["accepted"], g
        gid = g["goal_id"]
        _wait_feedback(r, gid, n=10)
        reply = r.query("nav/cancel", {})
        assert reply["canceled"] == gid, reply
        res = r.wait_result(gid, timeout_s=10.0)
        assert res["outcome"] == "canceled", res
        st = r.wait_status(lambda s: s["mode"] == "idle" and s["active_goal"] is None,
                           timeout_s=10.0)
        # the robot brakes and stays put: two poses 1 s apart (3 s robot time) agree
        time.sleep(1.5)
        before = r.query("status", {})
        time.sleep(1.0)
        after = r.query("status", {})
        assert abs(after["x_mm"] - before["x_mm"]) < 5.0, (before, after)
        assert abs(after["y_mm"] - before["y_mm"]) < 5.0, (before, after)
        assert st["x_mm"] < 4500.0  # it did not go on to the goal
        again = r.query("nav/cancel", {})
        assert again["canceled"] is None
        assert "no active goal" in again["reason"], again
        ended = r.query("nav/cancel", {"goal_id": gid})
        assert ended["canceled"] is None
        assert "already ended" in ended["reason"], ended
        assert "canceled" in ended["reason"], ended


def test_feedback_progresses_and_results_can_be_queried(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FAST,
                      subscribe=("nav/result", "nav/feedback")) as r:
        g = r.query("nav/goal", {"x": 2.0, "y": 0.0})
        assert g["accepted"], g
        gid = g["goal_id"]
        res = r.wait_result(gid, timeout_s=60.0)
        assert res["outcome"] == "goal", res
        fb = _wait_feedback(r, gid, n=5, timeout_s=1.0)
        dist = [f["distance_remaining_m"] for f in fb]
        nav_t = [f["navigation_time_s"] for f in fb]
        assert dist[0] > 1.5, dist[:5]
        assert dist[-1] < 0.3, dist[-5:]
        # decreasing over the goal (allowing jitter of a few mm cycle to cycle)
        assert all(b <= a + 0.01 for a, b in zip(dist, dist[1:], strict=False)), dist
        assert all(b >= a for a, b in zip(nav_t, nav_t[1:], strict=False)), nav_t
        assert nav_t[-1] > nav_t[0]
        for f in fb:
            assert {"estimated_time_remaining_s", "recoveries"} <= f.keys()
        queried = r.query("nav/result", {"goal_id": gid})
        assert queried["goal_id"] == gid
        assert queried["outcome"] == res["outcome"]
        assert queried["message"] == res["message"]
        with pytest.raises(QueryError) as err:
            r.query("nav/result", {"goal_id": "ffffff-99"})
        assert err.value.body["kind"] == "unknown_goal", err.value.body


def test_a_place_goal_needs_a_map(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=FAST) as r:
        reply = r.query("nav/goal", {"place": "goal"})
        assert reply["accepted"] is False
        assert reply["goal_id"] is None
        assert "--map" in reply["reason"], reply


def test_place_goals_on_the_office_map(tmp_path: Path) -> None:
    with served_robot(tmp_path, "office", sim_args=FAST, serve_args=("--map", "office")) as r:
        reply = r.query("nav/goal", {"place": "goal"})
        assert reply["accepted"], reply
        assert reply["route_m"] is not None and reply["route_m"] > 12.0, reply
        canceled = r.query("nav/cancel", {})
        assert canceled["canceled"] == reply["goal_id"], canceled
        assert r.wait_result(reply["goal_id"], timeout_s=10.0)["outcome"] == "canceled"
        unknown = r.query("nav/goal", {"place": "kitchen"})
        assert unknown["accepted"] is False
        assert "kitchen" in unknown["reason"] and "goal" in unknown["reason"], unknown
        # a point near a wall or in a box is snapped to the nearest free cell (by design); a
        # point off the map has none
        outside = r.query("nav/goal", {"x": 20.0, "y": 20.0})
        assert outside["accepted"] is False
        assert outside["reason"].startswith("unreachable"), outside
        status = r.query("status", {})
        assert status["frame"] == "map"
        assert status["counters"]["goals_refused"] == 2, status["counters"]


def test_a_run_folder_per_goal_and_the_event_log(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "4")) as r:
        g = r.query("nav/goal", {"x": 1.0, "y": 0.0})
        assert g["accepted"], g
        gid = g["goal_id"]
        res = r.wait_result(gid, timeout_s=60.0)
        assert res["outcome"] == "goal", res
        run = r.runs / gid
        assert res["run_folder"] is not None and Path(res["run_folder"]) == run
        assert wait_for((run / "metrics.json").exists, timeout=5.0)
        metrics = json.loads((run / "metrics.json").read_text(encoding="utf-8"))
        assert metrics["outcome"] == "goal"
        assert metrics["goal_id"] == gid
        events = [json.loads(line) for line in
                  (r.runs / "events.jsonl").read_text(encoding="utf-8").splitlines()]
        kinds = [(e.get("event") or e.get("kind") or e.get("type"), e.get("goal_id"))
                 for e in events]
        assert ("goal_accepted", gid) in kinds, events
        assert ("goal_result", gid) in kinds, events
        report = subprocess.run([P2DX, "report", str(run)], capture_output=True, text=True,
                                timeout=120)
        assert report.returncode == 0, report.stderr
