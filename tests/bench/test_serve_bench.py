"""`p2dx bench --only serve`'s figures are real numbers: a short session (emulator on a pty,
the service in its own process, a Zenoh client) yields samples in every window. No timing
thresholds: the figures are judged in BENCHMARKS.md, not here."""

from __future__ import annotations

import math

import pytest

from p2dx_benchmarks.serve_bench import WINDOWS, ServeBenchOptions, run_serve_bench


def _real(p50: float, p99: float, n: int) -> bool:
    return n > 0 and math.isfinite(p50) and math.isfinite(p99) and p99 >= p50 > 0.0


@pytest.mark.timeout(180)
def test_a_quick_serve_session_has_real_figures() -> None:
    res = run_serve_bench(ServeBenchOptions(navigate_s=3.0, idle_s=1.5, teleop_s=1.5, preempt_s=0.0,
                                            floor_samples=5))
    # the preempt window's U-turns may have no fused cycle in a short run: it is left out here
    assert set(res["windows"]) == set(WINDOWS) - {"preempt"}
    for name, w in res["windows"].items():
        lat, comp = w["latency"], w["compute"]
        assert _real(lat["p50_ms"], lat["p99_ms"], lat["n"]), (name, lat)
        assert _real(comp["p50_us"], comp["p99_us"], comp["n"]), (name, comp)
        assert lat["max_ms"] >= lat["p99_ms"] and lat["min_ms"] <= lat["p50_ms"], (name, lat)
        assert comp["n"] == w["cycles_in_mode"] > 0, (name, w)
    # the headline figures are the navigate window's
    nav = res["windows"]["navigate"]
    assert res["p99_ms"] == nav["latency"]["p99_ms"]
    assert res["compute_p99_us"] == nav["compute"]["p99_us"]
    assert _real(res["p50_ms"], res["p99_ms"], res["samples"])
    assert _real(res["compute_p50_us"], res["compute_p99_us"], res["compute_samples"])
    assert set(res["targets_met"]) == {"p99_ms", "compute_p99_us"}
    # everything was on: the client heard every telemetry key of a navigating service
    heard = nav["samples_received"]
    for key in ("state", "fusion", "command", "health", "nav/feedback"):
        assert heard.get(key, 0) > 0, (key, heard)
    assert res["goals"]["sent"] >= 1
    assert res["cycles"] > 0
    health = res["health"]
    assert health["cycles"] > 0 and health["cycle_p99_us"] >= health["cycle_p50_us"] > 0.0


@pytest.mark.timeout(180)
def test_a_quick_ros2_serve_session_has_real_figures() -> None:
    """`p2dx bench --only serve_ros2`: the same windows with the service also a ROS 2 node and
    an rclpy subscriber (its own process, domain 61) to everything the node publishes."""
    res = run_serve_bench(ServeBenchOptions(navigate_s=3.0, idle_s=1.5, teleop_s=1.5, preempt_s=0.0,
                                            floor_samples=5, ros2=True, ros_domain=61))
    # the preempt window's U-turns may have no fused cycle in a short run: it is left out here
    assert set(res["windows"]) == set(WINDOWS) - {"preempt"}
    for name, w in res["windows"].items():
        lat, comp = w["latency"], w["compute"]
        assert _real(lat["p50_ms"], lat["p99_ms"], lat["n"]), (name, lat)
        assert _real(comp["p50_us"], comp["p99_us"], comp["n"]), (name, comp)
        # the subscriber heard the per-SIP topics within each window
        rx = w["ros"]["received"]
        for topic in ("pose", "sonar_pointcloud2", "battery_voltage", "sonar/range_0"):
            assert rx[topic] > 0, (name, topic, rx)
        delay = w["ros"]["pose_delay"]
        assert _real(delay["p50_ms"], delay["p99_ms"], delay["n"]), (name, delay)
    assert _real(res["p50_ms"], res["p99_ms"], res["samples"])
    assert _real(res["compute_p50_us"], res["compute_p99_us"], res["compute_samples"])
    ros = res["ros2"]
    rx = ros["received"]
    assert rx["pose"] > 0 and rx["sonar_pointcloud2"] > 0, rx  # the cloud was really published
    assert rx["/diagnostics"] > 0 and rx["motors_state"] >= 1, rx
    assert all(rx[f"sonar/range_{i}"] > 0 for i in range(16)), rx
    # no --map: only the goal's sonar grid is on map, about once a second while it drives
    assert 1 <= rx["map"] <= 10
    assert ros["missing_at_end"] == []
    assert ros["received_total"] == sum(rx.values())
    # dropping is allowed under load (figures, not a judgement): a count, and the same count
    # health published over Zenoh at most (health is a second or so older)
    assert isinstance(ros["ros_dropped"], int) and ros["ros_dropped"] >= 0
    assert isinstance(ros["health_ros_dropped"], int)
    assert 0 <= ros["health_ros_dropped"] <= ros["ros_dropped"]
    assert res["health"]["ros_dropped"] == ros["health_ros_dropped"]
    assert ros["publish_errors"] == 0
    assert ros["published"] >= rx["pose"]
    assert ros["first_pose_s"] > 0.0
