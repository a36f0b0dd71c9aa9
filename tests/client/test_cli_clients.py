"""`p2dx goto`, `cancel`, `motors`, `robots`, `robot-status` against the fake service: exit
codes and output lines (goto as a subprocess of the installed `p2dx`, as a user runs it)."""

from __future__ import annotations

import json
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fusion_runtime.cli.clients import (
    GoalProgress,
    accepted_line,
    format_progress,
    parse_target,
    result_line,
)
from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.main import main
from p2dx_interface import NavFeedbackPayload, NavGoalReply
from tests.client.fake_service import FakeService, Plan
from tests.support.emulated import free_port

P2DX = Path(sys.executable).parent / "p2dx"

pytestmark = pytest.mark.skipif(not P2DX.exists(), reason=f"{P2DX} is not installed")


def _p2dx(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(P2DX), *argv], capture_output=True, text=True, timeout=timeout_s)


def test_goto_reached_is_exit_0(service: FakeService) -> None:
    run = _p2dx("goto", "dock", "--connect", service.endpoint)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == [
        "goal g1 accepted (route 12.3 m)",
        "goal g1: goal: reached the goal; final error 0.08 m after 23.4 s"]


def test_goto_no_progress_is_exit_1(service: FakeService) -> None:
    run = _p2dx("goto", "stuck", "--connect", service.endpoint, "--robot", "p2dx")
    assert run.returncode == 1, run.stderr
    assert run.stdout.splitlines()[-1] == (
        "goal g1: no_progress: no progress for 20 s; final error 1.90 m after 23.4 s")


def test_goto_refused_is_exit_2_with_the_reason(service: FakeService) -> None:
    run = _p2dx("goto", "nowhere", "--connect", service.endpoint)
    assert run.returncode == 2
    assert run.stderr.strip() == "p2dx goto: refused: no place named 'nowhere' in the map"
    assert run.stdout == ""


def test_goto_numbers_and_no_wait(service: FakeService) -> None:
    run = _p2dx("goto", "--goal", "-1.5,2,-90", "--no-wait", "--connect", service.endpoint)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "goal g1 accepted"
    goal = service.goals[0]
    assert (goal.x, goal.y, goal.th) == (-1.5, 2.0, -90.0)


def test_goto_without_a_service_for_the_robot_is_one_line_exit_1(service: FakeService) -> None:
    run = _p2dx("goto", "dock", "--connect", service.endpoint, "--robot", "ghost", "--timeout", "1")
    assert run.returncode == 1
    assert run.stderr.strip() == ("p2dx goto: no answer from p2dx/ghost/nav/goal within 1 s "
                                  "(is p2dx serve running with --robot ghost?)")


def test_goto_without_any_service_is_one_line_exit_1() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = _p2dx("goto", "dock", "--connect", endpoint)
    assert run.returncode == 1
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"p2dx goto: cannot connect to {endpoint}")
    assert "Traceback" not in run.stderr


@pytest.mark.parametrize(("target", "named"), [("1,x", "'1,x'"), ("1,2,3,4", "'1,2,3,4'"),
                                               ("1e9,0", "within 1000 m"),
                                               ("1,2,500", "th")])
def test_goto_bad_target_is_exit_2_naming_it(target: str, named: str) -> None:
    run = _p2dx("goto", target, "--connect", "tcp/127.0.0.1:1")
    assert run.returncode == 2
    assert run.stderr.startswith("p2dx goto: target: ") and named in run.stderr
    assert "Traceback" not in run.stderr


def _readline(proc: subprocess.Popen[str], timeout_s: float) -> str:
    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout_s):
            raise AssertionError(f"no output within {timeout_s} s")
    return proc.stdout.readline()


def test_goto_ctrl_c_cancels_the_goal_and_exits_130(service: FakeService) -> None:
    proc = subprocess.Popen([str(P2DX), "goto", "long", "--connect", service.endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _readline(proc, 30.0).strip() == "goal g1 accepted (route 12.3 m)"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130
    assert err.strip().endswith("p2dx goto: interrupted; canceled g1")
    assert [c.goal_id for c in service.cancels] == ["g1"]
    assert service.results["g1"].outcome == "canceled"


def test_motors_cancel_status_robots_in_process(service: FakeService,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    ep = ["--connect", service.endpoint]
    assert main(["motors", "on", *ep]) == 0
    assert capsys.readouterr().out == "motors on: ok (motors enabled, 1 ENABLE sent)\n"
    service.motors_refusal = "the e-stop is pressed"
    assert main(["motors", "on", *ep]) == 1
    assert capsys.readouterr().err == "p2dx motors: refused: the e-stop is pressed\n"

    assert main(["cancel", *ep]) == 1
    assert capsys.readouterr().out == "nothing canceled: no such active goal\n"

    assert main(["robot-status", *ep]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "robot       p2dx"
    assert "pose        x 1.234 m  y -0.500 m  th 12.0 deg (odometry frame)" in lines
    assert main(["robot-status", "--json", *ep]) == 0
    assert json.loads(capsys.readouterr().out)["schema"] == "p2dx.status/1"

    deadline = time.monotonic() + 5.0
    while True:
        assert main(["robots", *ep]) == 0
        out = capsys.readouterr().out
        if out == "p2dx\n" or time.monotonic() > deadline:
            break
    assert out == "p2dx\n"
    service.undeclare_alive()
    deadline = time.monotonic() + 5.0
    while True:
        assert main(["robots", *ep, "--timeout", "0.5"]) == 0
        out = capsys.readouterr().out
        if out == "" or time.monotonic() > deadline:
            break
    assert out == ""


def test_cancel_an_active_goal_in_process(service: FakeService,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    service.plans["long"] = Plan(never=True, feedback=0)
    assert main(["goto", "long", "--no-wait", "--connect", service.endpoint]) == 0
    assert capsys.readouterr().out == "goal g1 accepted (route 12.3 m)\n"
    assert main(["cancel", "--goal-id", "g1", "--connect", service.endpoint]) == 0
    assert capsys.readouterr().out == "canceled goal g1\n"


def test_parse_target() -> None:
    assert parse_target("dock") == "dock"
    assert parse_target("2,-1.5") == (2.0, -1.5)
    assert parse_target("2,1,90") == (2.0, 1.0, 90.0)
    with pytest.raises(UsageError, match="target: 'nan,1' is not a finite position"):
        parse_target("nan,1")


def test_lines_and_progress() -> None:
    reply = NavGoalReply(robot="p2dx", goal_id="g7", accepted=True, preempted="g6", route_m=12.34)
    assert accepted_line(reply) == "goal g7 accepted (route 12.3 m, preempted g6)"
    feedback = NavFeedbackPayload(robot="p2dx", t=5.0, goal_id="g7", x_mm=0, y_mm=0, th_rad=0,
                                  distance_remaining_m=3.0, navigation_time_s=12.0,
                                  estimated_time_remaining_s=None, recoveries=2)
    line = format_progress(feedback, 12.0, width=8)
    assert line == "[######  ]  75.0%    3.00 m left    12.0 s  ETA ?  recoveries 2"

    class Tty:
        def __init__(self) -> None:
            self.text = ""

        def write(self, text: str) -> None:
            self.text += text

        def flush(self) -> None:
            pass

        def isatty(self) -> bool:
            return False

    out = Tty()
    progress = GoalProgress(None, force=True, out=out)  # type: ignore[arg-type]
    progress.draw(feedback)  # the first distance is the whole way
    progress.done()
    assert out.text.startswith("\r[") and "0.0%" in out.text and out.text.endswith("\n")
    quiet = GoalProgress(None, out=out)  # type: ignore[arg-type]
    assert not quiet.enabled


def test_result_line_without_error() -> None:
    from p2dx_interface import NavResultPayload

    result = NavResultPayload(robot="p2dx", t=1.0, goal_id="g2", outcome="link_lost",
                              message="the link went", x_mm=None, y_mm=None, th_rad=None,
                              goal={}, error_m=None, navigation_time_s=4.25, metrics={},
                              run_folder=None)
    assert result_line(result) == "goal g2: link_lost: the link went; final error unknown after 4.2 s"
