"""p2dx_client against a fake service on a real Zenoh session: queries, refusals, goals,
feedback, results (published and queried), streams, liveliness and no answer at all."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import zenoh

from p2dx_client import (
    ClientError,
    NoReply,
    Refused,
    Robot,
    client_config,
    goal_request,
    open_client,
    robots,
)
from p2dx_interface import keys
from tests.client.fake_service import FakeService, Plan
from tests.support.emulated import free_port, wait_for


def test_goto_accepted_gets_feedback_and_the_published_result(session: zenoh.Session,
                                                              service: FakeService) -> None:
    service.plans["dock"] = Plan(feedback=6, period_s=0.05)
    with Robot(session=session) as robot:
        goal = robot.goto("dock")
        assert goal.goal_id == "g1" and goal.reply.accepted and goal.reply.route_m == 12.3
        first = goal.feedback(timeout_s=3.0)
        assert first is not None and first.goal_id == "g1"
        result = goal.wait(timeout_s=5.0)
        assert goal.done and result.goal_id == "g1" and result.outcome == "goal"
        assert result.error_m == pytest.approx(0.08)
    assert service.goals[0].place == "dock"


def test_goto_numeric_goal_sends_metres_and_degrees(session: zenoh.Session,
                                                    service: FakeService) -> None:
    with Robot(session=session) as robot:
        goal = robot.goto((2.0, -1.5), th_deg=90)
        assert goal.wait(timeout_s=5.0).outcome == "goal"
        robot.goto((1, 2, -45)).close()
    sent = service.goals
    assert (sent[0].x, sent[0].y, sent[0].th, sent[0].place) == (2.0, -1.5, 90.0, None)
    assert (sent[1].x, sent[1].y, sent[1].th) == (1.0, 2.0, -45.0)


def test_feedbacks_iterator_ends_with_the_result(session: zenoh.Session,
                                                 service: FakeService) -> None:
    service.plans["dock"] = Plan(feedback=8, period_s=0.05)
    with Robot(session=session) as robot:
        goal = robot.goto("dock")
        stream = goal.feedbacks()
        seen = []
        while (item := stream.get(timeout_s=3.0)) is not None:
            seen.append(item)
        assert stream.closed and goal.done
        assert seen and all(f.goal_id == goal.goal_id for f in seen)
        indexes = [round(f.t * 10) for f in seen]
        assert indexes == sorted(indexes)


def test_a_result_published_before_the_reply_is_not_missed(session: zenoh.Session,
                                                           service: FakeService) -> None:
    with Robot(session=session) as robot:
        goal = robot.goto("fast")
        assert goal.wait(timeout_s=5.0, poll_s=60.0).outcome == "goal"


def test_wait_falls_back_to_the_result_query(session: zenoh.Session,
                                             service: FakeService) -> None:
    # "quiet" never publishes: only the nav/result queryable holds the result.
    with Robot(session=session) as robot:
        goal = robot.goto("quiet")
        assert wait_for(lambda: "g1" in service.results, timeout=5.0)
        started = time.monotonic()
        result = goal.wait(timeout_s=5.0, poll_s=0.2)
        assert result.goal_id == "g1" and result.outcome == "goal"
        assert time.monotonic() - started < 3.0


def test_wait_times_out_with_no_reply_while_the_goal_runs(session: zenoh.Session,
                                                          service: FakeService) -> None:
    with Robot(session=session) as robot:
        goal = robot.goto("long")
        with pytest.raises(NoReply) as info:
            goal.wait(timeout_s=0.3, poll_s=0.1)
        assert info.value.key == "p2dx/p2dx/nav/result" and "result of goal g1" in str(info.value)
        assert goal.cancel().canceled == "g1"
        assert goal.wait(timeout_s=5.0).outcome == "canceled"


def test_goto_refused_carries_the_reason(session: zenoh.Session, service: FakeService) -> None:
    with Robot(session=session) as robot, pytest.raises(Refused) as info:
        robot.goto("nowhere")
    assert info.value.kind == "refused"
    assert info.value.reason == "no place named 'nowhere' in the map"
    assert info.value.key == "p2dx/p2dx/nav/goal"


def test_result_query_error_reply_is_refused_with_kind(session: zenoh.Session,
                                                       service: FakeService) -> None:
    with Robot(session=session) as robot:
        with pytest.raises(Refused) as info:
            robot.result("g99")
        assert (info.value.kind, info.value.reason) == ("unknown_goal", "no goal g99")
        goal = robot.goto("long")
        with pytest.raises(Refused) as active:
            robot.result(goal.goal_id)
        assert active.value.kind == "active"
        reply = robot.cancel()
        assert reply.canceled == goal.goal_id
        assert robot.result(goal.goal_id).outcome == "canceled"
        assert robot.cancel().canceled is None


def test_motors_ok_and_refused(session: zenoh.Session, service: FakeService) -> None:
    with Robot(session=session) as robot:
        reply = robot.motors(True)
        assert reply.ok and reply.enable and reply.motors_enabled
        service.motors_refusal = "motors stay off: is the e-stop pressed?"
        with pytest.raises(Refused) as info:
            robot.motors(True)
    assert info.value.kind == "refused"
    assert info.value.reason == "motors stay off: is the e-stop pressed?"
    assert info.value.reply is not None and info.value.reply.tries == 3  # type: ignore[attr-defined]


def test_status_parses(session: zenoh.Session, service: FakeService) -> None:
    with Robot(session=session) as robot:
        status = robot.status()
    assert status.robot == "p2dx" and status.link == "connected" and status.battery == "ok"
    assert status.x_mm == 1234.0 and status.counters["goals"] == 0


def test_state_and_states(session: zenoh.Session, service: FakeService) -> None:
    with Robot(session=session) as robot:
        stream = robot.states(capacity=4)
        done = threading.Event()

        def publish() -> None:  # until the reader has what it needs
            i = 0
            while not done.wait(0.02):
                i += 1
                service.publish(keys.STATE, service.state(t=float(i)))

        publisher = threading.Thread(target=publish, name="test-publisher")
        publisher.start()
        try:
            one = robot.state(timeout_s=3.0)
            assert one.robot == "p2dx" and one.sonar_mm[2] == 420.0
            first = stream.get(timeout_s=3.0)
            second = stream.get(timeout_s=3.0)
            assert first is not None and second is not None and second.t > first.t
        finally:
            done.set()
            publisher.join(timeout=5.0)
        # a sample that is not a StatePayload is counted, not queued
        service.session.put(service.key(keys.STATE), b'{"schema": "p2dx.state/2"}')
        assert wait_for(lambda: stream.invalid == 1, timeout=3.0)
    assert stream.closed and list(stream) == []


def test_state_without_publisher_is_no_reply(session: zenoh.Session,
                                             service: FakeService) -> None:
    with Robot(session=session) as robot, pytest.raises(NoReply) as info:
        robot.state(timeout_s=0.2)
    assert info.value.key == "p2dx/p2dx/state" and isinstance(info.value, TimeoutError)


def test_teleop_streams_at_about_10_hz_and_stops_after_the_zero(session: zenoh.Session,
                                                                service: FakeService) -> None:
    with Robot(session=session) as robot:
        robot.teleop(150, -20)
        assert wait_for(lambda: bool(service.commands()), timeout=3.0)
        t0 = service.commands()[0][0]
        assert wait_for(lambda: service.commands()[-1][0] >= t0 + 1.0, timeout=3.0)
        in_first_second = [c for t, c in service.commands() if t < t0 + 1.0]
        assert 6 <= len(in_first_second) <= 14
        assert all((c.v_mm_s, c.w_deg_s) == (150.0, -20.0) for c in in_first_second)
        robot.teleop(-80, 0)  # a change goes out at once, not at the next period
        assert wait_for(lambda: service.commands()[-1][1].v_mm_s == -80.0, timeout=0.5)
        robot.teleop_stop()
        assert not robot.teleop_streaming
        assert wait_for(lambda: service.commands()[-1][1].v_mm_s == 0.0, timeout=3.0)
        count = len(service.commands())
        service.cmd_vel_event.clear()
        assert not service.cmd_vel_event.wait(0.5)  # nothing after the zero
        assert len(service.commands()) == count
        last = service.commands()[-1][1]
        assert (last.v_mm_s, last.w_deg_s) == (0.0, 0.0)


def test_close_stops_teleop_with_a_zero(session: zenoh.Session, service: FakeService) -> None:
    robot = Robot(session=session, teleop_rate_hz=20.0)
    robot.teleop(100, 0)
    assert wait_for(lambda: len(service.commands()) >= 3, timeout=3.0)
    robot.close()
    assert wait_for(lambda: service.commands()[-1][1].v_mm_s == 0.0, timeout=3.0)
    with pytest.raises(ClientError):
        robot.teleop(1, 0)


def test_teleop_speed_out_of_range_is_value_error(session: zenoh.Session,
                                                  service: FakeService) -> None:
    with Robot(session=session) as robot, pytest.raises(ValueError, match="w_deg_s"):
        robot.teleop(0, 999)


def test_robots_lists_live_tokens_only(session: zenoh.Session, service: FakeService) -> None:
    other = FakeService(robot="r2-d2", alive=True)
    try:
        other_client = open_client([other.endpoint])
        try:
            assert wait_for(lambda: robots(other_client, timeout_s=0.5) == ["r2-d2"], timeout=5.0)
        finally:
            other_client.close()
        assert wait_for(lambda: robots(session, timeout_s=0.5) == ["p2dx"], timeout=5.0)
        service.undeclare_alive()
        assert wait_for(lambda: robots(session, timeout_s=0.5) == [], timeout=5.0)
        service.declare_alive()
        assert wait_for(lambda: robots([service.endpoint], timeout_s=0.5) == ["p2dx"],
                        timeout=5.0)
    finally:
        other.close()


def test_no_reply_when_nobody_serves_the_robot(session: zenoh.Session,
                                               service: FakeService) -> None:
    with Robot("ghost", session=session, timeout_s=0.3) as robot:
        with pytest.raises(NoReply) as info:
            robot.status()
        assert info.value.key == "p2dx/ghost/status" and info.value.timeout_s == 0.3
        with pytest.raises(NoReply):
            robot.goto("dock")
    assert str(info.value) == "no answer from p2dx/ghost/status within 0.3 s"


def test_no_reply_when_the_service_does_not_answer_in_time(session: zenoh.Session,
                                                           service: FakeService) -> None:
    service.mute.add(keys.STATUS)
    with Robot(session=session, timeout_s=0.3) as robot:
        started = time.monotonic()
        with pytest.raises(NoReply):
            robot.status()
        assert time.monotonic() - started >= 0.25


def test_connect_failure_names_the_endpoint() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(ClientError, match=f"cannot connect to {endpoint}"):
        Robot(connect=[endpoint])


def test_bad_robot_name_and_bad_goals() -> None:
    with pytest.raises(ClientError, match="robot name"):
        Robot("a/b", connect=["tcp/127.0.0.1:1"])
    with pytest.raises(ValueError, match="heading"):
        goal_request("dock", th_deg=10)
    with pytest.raises(ValueError, match="twice"):
        goal_request((1.0, 2.0, 3.0), th_deg=10)
    with pytest.raises(ValueError):
        goal_request((float("nan"), 0.0))
    assert goal_request((1, 2)).model_dump(exclude_none=True, by_alias=True) == {
        "schema": "p2dx.nav_goal/1", "x": 1.0, "y": 2.0}


def test_client_config_rules(tmp_path: Path) -> None:
    def get(config: zenoh.Config, key: str) -> object:
        return json.loads(config.get_json(key))

    config = client_config(["tcp/10.0.0.5:7447"])
    assert get(config, "mode") == "client"
    assert get(config, "connect/endpoints") == ["tcp/10.0.0.5:7447"]
    assert get(config, "scouting/multicast/enabled") is False
    assert get(client_config(), "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    path = tmp_path / "z.json5"
    path.write_text('{mode: "peer", connect: {endpoints: ["tcp/10.0.0.9:7447"]}}')
    from_file = client_config(None, path)
    assert get(from_file, "mode") == "peer"
    assert get(from_file, "connect/endpoints") == ["tcp/10.0.0.9:7447"]
    assert get(from_file, "scouting/multicast/enabled") is False
    assert get(client_config(["tcp/1.2.3.4:1"], path), "connect/endpoints") == ["tcp/1.2.3.4:1"]
    with pytest.raises(ClientError, match="does not exist"):
        client_config(None, tmp_path / "missing.json5")
