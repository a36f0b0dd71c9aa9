"""`p2dx goto`, `cancel`, `motors`, `robots` and `robot-status`: clients of `p2dx serve` over
Zenoh (p2dx_client). Exit codes: 0 done, 1 failed or no answer, 2 refused or a bad argument,
130 interrupted (a goal being waited for is canceled first)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from pydantic import ValidationError

from fusion_runtime.cli.common import install_sigterm
from fusion_runtime.cli.errors import UsageError
from p2dx_client import (
    ClientError,
    NoReply,
    Refused,
    Robot,
    Target,
    goal_request,
    open_client,
    robots,
)
from p2dx_interface import (
    NavFeedbackPayload,
    NavGoalReply,
    NavResultPayload,
    StatusReply,
    TelemetryConfigError,
    keys,
)

__all__ = [
    "add_client_parsers", "add_client_args", "parse_target", "open_robot", "accepted_line",
    "result_line", "format_progress", "status_lines", "GoalProgress",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_REFUSED = 2
EXIT_INTERRUPTED = 130


# -- arguments --------------------------------------------------------------------------------

def _robot_name(text: str) -> str:
    try:
        return keys.validate_robot_name(text)
    except TelemetryConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a time > 0 s, got {text!r}")
    return value


def add_client_args(p: argparse.ArgumentParser, timeout_s: float = 5.0,
                    robot: bool = True) -> None:
    """The options every client of `p2dx serve` takes: robot (unless ``robot`` is false),
    Zenoh endpoints or file, and the answer's timeout (default ``timeout_s``)."""
    if robot:
        p.add_argument("--robot", type=_robot_name, default="p2dx", metavar="NAME",
                       help="the robot's name, as given to p2dx serve (default p2dx)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of the service (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", metavar="FILE", help="standard Zenoh JSON5 configuration")
    p.add_argument("--timeout", type=_positive_seconds, default=timeout_s, metavar="S",
                   help=f"how long to wait for the service's answer (default {timeout_s:g} s)")


def parse_target(text: str) -> Target:
    """``PLACE`` or ``X,Y[,TH]`` (metres, degrees) as a goal target; UsageError naming the
    argument otherwise."""
    if "," not in text:
        target: Target = text.strip()
    else:
        parts = text.split(",")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            numbers = [float(p) for p in parts]
        except ValueError:
            raise UsageError(f"target: expected PLACE or X,Y[,TH] in metres and degrees, "
                             f"got {text!r}") from None
        if not all(math.isfinite(n) for n in numbers) or max(map(abs, numbers[:2])) > 1000:
            raise UsageError(f"target: {text!r} is not a finite position within 1000 m")
        target = ((numbers[0], numbers[1]) if len(numbers) == 2
                  else (numbers[0], numbers[1], numbers[2]))
    try:
        goal_request(target)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        field = ".".join(str(p) for p in first["loc"]) or "target"
        raise UsageError(f"target: {text!r}: {field}: {first['msg']}") from None
    return target


def _zenoh_config(args: argparse.Namespace) -> str | None:
    if args.zenoh_config is not None and not Path(args.zenoh_config).is_file():
        raise UsageError(f"--zenoh-config: no such file {args.zenoh_config}")
    return str(args.zenoh_config) if args.zenoh_config is not None else None


def open_robot(args: argparse.Namespace) -> Robot:
    """The Robot the common options name. UsageError for a missing --zenoh-config file;
    ClientError when the service cannot be reached."""
    return Robot(args.robot, connect=args.connect, config_file=_zenoh_config(args),
                 timeout_s=args.timeout)


def _failed(command: str, args: argparse.Namespace, exc: ClientError) -> int:
    """One line on stderr for a client failure; exit 1."""
    if isinstance(exc, NoReply):
        hint = f" (is p2dx serve running with --robot {getattr(args, 'robot', 'p2dx')}?)"
        print(f"p2dx {command}: {exc}{hint}", file=sys.stderr)
    elif "cannot connect" in str(exc):
        print(f"p2dx {command}: {exc} (is p2dx serve running?)", file=sys.stderr)
    else:
        print(f"p2dx {command}: {exc}", file=sys.stderr)
    return EXIT_FAILED


def _with_robot(command: str, args: argparse.Namespace, body: Callable[[Robot], int]) -> int:
    try:
        with open_robot(args) as robot:
            return body(robot)
    except ClientError as exc:
        return _failed(command, args, exc)


# -- what is printed --------------------------------------------------------------------------

def accepted_line(reply: NavGoalReply) -> str:
    """``goal g1 accepted (route 12.3 m)``, naming the goal it preempted if any."""
    notes = []
    if reply.route_m is not None:
        notes.append(f"route {reply.route_m:.1f} m")
    if reply.preempted is not None:
        notes.append(f"preempted {reply.preempted}")
    return f"goal {reply.goal_id} accepted" + (f" ({', '.join(notes)})" if notes else "")


def result_line(result: NavResultPayload) -> str:
    """``goal g1: goal: reached; final error 0.08 m after 23.4 s``."""
    error = "unknown" if result.error_m is None else f"{result.error_m:.2f} m"
    return (f"goal {result.goal_id}: {result.outcome}: {result.message}; "
            f"final error {error} after {result.navigation_time_s:.1f} s")


def format_progress(feedback: NavFeedbackPayload, total_m: float, width: int = 24) -> str:
    """One progress line: bar, distance left (m), elapsed (s), ETA (s), recoveries."""
    left = feedback.distance_remaining_m
    frac = 1.0 if total_m <= 0.0 else min(1.0, max(0.0, 1.0 - left / total_m))
    bar = "#" * int(round(frac * width))
    eta = feedback.estimated_time_remaining_s
    return (f"[{bar:<{width}s}] {frac * 100:5.1f}%  {left:6.2f} m left  "
            f"{feedback.navigation_time_s:6.1f} s  ETA {'?' if eta is None else f'{eta:.0f} s'}  "
            f"recoveries {feedback.recoveries}")


class GoalProgress:
    """The goal's progress line on ``out`` (stderr), redrawn in place; drawn only on a
    terminal unless ``force``. The whole way is ``route_m`` or the first distance left."""

    def __init__(self, route_m: float | None, enabled: bool = True, force: bool = False,
                 out: TextIO | None = None) -> None:
        self.out = sys.stderr if out is None else out
        self.enabled = force or (enabled and self.out.isatty())
        self.total_m = route_m
        self._width = 0

    def draw(self, feedback: NavFeedbackPayload) -> None:
        """Redraw the line for ``feedback``."""
        if self.total_m is None:
            self.total_m = max(feedback.distance_remaining_m, 1e-3)
        if not self.enabled:
            return
        line = format_progress(feedback, self.total_m)
        self.out.write("\r" + line.ljust(self._width))
        self.out.flush()
        self._width = len(line)

    def done(self) -> None:
        """End the line (a newline) if one was drawn."""
        if self._width:
            self.out.write("\n")
            self.out.flush()
            self._width = 0


def status_lines(status: StatusReply) -> list[str]:
    """The StatusReply as readable lines (m, deg, V)."""

    def metres(mm: float | None) -> str:
        return "?" if mm is None else f"{mm / 1000.0:.3f} m"

    heading = "?" if status.th_rad is None else f"{math.degrees(status.th_rad):.1f} deg"
    motors = {True: "on", False: "off", None: "unknown"}[status.motors_enabled]
    battery = "?" if status.battery_v is None else f"{status.battery_v:.1f} V"
    counters = " ".join(f"{k}={v}" for k, v in sorted(status.counters.items())) or "-"
    return [
        f"robot       {status.robot}",
        f"link        {status.link} (connected {status.connected_s:.1f} s, "
        f"service up {status.uptime_s:.1f} s)",
        f"mode        {status.mode}",
        f"pose        x {metres(status.x_mm)}  y {metres(status.y_mm)}  th {heading} "
        f"({status.frame} frame)",
        f"battery     {battery} ({status.battery})",
        f"motors      {motors}",
        f"goal        {status.active_goal or '-'}",
        f"unobserved  {status.unobserved_mm:.0f} mm",
        f"counters    {counters}",
    ]


# -- the commands -----------------------------------------------------------------------------

def cmd_goto(args: argparse.Namespace) -> int:
    """Send a goal; unless --no-wait, show its progress and print its result."""
    if (args.target is None) == (args.goal is None):
        raise UsageError("give the goal once: PLACE|X,Y[,TH] or --goal X,Y[,TH]")
    target = parse_target(args.target if args.target is not None else args.goal)
    install_sigterm()  # a terminated goto cancels its goal like Ctrl-C

    def body(robot: Robot) -> int:
        try:
            goal = robot.goto(target)
        except Refused as exc:
            print(f"p2dx goto: refused: {exc.reason}", file=sys.stderr)
            return EXIT_REFUSED
        progress = GoalProgress(goal.reply.route_m, enabled=not args.quiet)
        try:  # from here on, Ctrl-C cancels the accepted goal
            print(accepted_line(goal.reply), flush=True)
            if args.no_wait:
                return EXIT_OK
            result = goal.wait(on_feedback=progress.draw)
        except KeyboardInterrupt:
            progress.done()
            try:
                reply = goal.cancel()
            except ClientError as exc:
                print(f"p2dx goto: interrupted; could not cancel goal {goal.goal_id}: {exc}",
                      file=sys.stderr)
                return EXIT_INTERRUPTED
            done = reply.canceled or f"nothing ({reply.reason})"
            print(f"p2dx goto: interrupted; canceled {done}", file=sys.stderr)
            return EXIT_INTERRUPTED
        finally:
            progress.done()
        print(result_line(result), flush=True)
        return EXIT_OK if result.outcome == "goal" else EXIT_FAILED

    return _with_robot("goto", args, body)


def cmd_cancel(args: argparse.Namespace) -> int:
    """Cancel the active goal (or --goal-id); exit 1 when nothing was canceled."""

    def body(robot: Robot) -> int:
        reply = robot.cancel(args.goal_id)
        if reply.canceled is None:
            print(f"nothing canceled: {reply.reason or 'no active goal'}")
            return EXIT_FAILED
        print(f"canceled goal {reply.canceled}")
        return EXIT_OK

    return _with_robot("cancel", args, body)


def cmd_motors(args: argparse.Namespace) -> int:
    """Switch the motors on or off and print what the SIPs show."""
    on = args.state == "on"

    def body(robot: Robot) -> int:
        try:
            reply = robot.motors(on, timeout_s=args.timeout)
        except Refused as exc:
            print(f"p2dx motors: refused: {exc.reason}", file=sys.stderr)
            return EXIT_FAILED
        shown = {True: "enabled", False: "disabled", None: "unknown"}[reply.motors_enabled]
        print(f"motors {args.state}: ok (motors {shown}, {reply.tries} ENABLE sent)")
        return EXIT_OK

    return _with_robot("motors", args, body)


def cmd_initial_pose(args: argparse.Namespace) -> int:
    """Tell p2dx serve where the robot is: its localization starts again there."""
    from fusion_runtime.cli.sim import parse_pose

    try:
        x_mm, y_mm, th_deg = parse_pose(args.pose)
    except UsageError as exc:
        raise UsageError(str(exc).replace("--pose", "initial-pose")) from None

    def body(robot: Robot) -> int:
        try:
            reply = robot.initial_pose(x_mm / 1000.0, y_mm / 1000.0, th_deg, args.std_xy,
                                       args.std_th, timeout_s=args.timeout)
        except Refused as exc:
            print(f"p2dx initial-pose: refused: {exc.reason}", file=sys.stderr)
            return EXIT_FAILED
        except ValueError as exc:
            raise UsageError(f"initial-pose: {exc}") from None
        print(f"initial pose: ({(reply.x_mm or 0) / 1000:.3f}, {(reply.y_mm or 0) / 1000:.3f}, "
              f"{math.degrees(reply.th_rad or 0):.1f} deg) +- {args.std_xy:g} m, "
              f"{args.std_th:g} deg: localization starts again there")
        return EXIT_OK

    return _with_robot("initial-pose", args, body)


def cmd_robots(args: argparse.Namespace) -> int:
    """Print the name of each robot whose service is connected to it, one a line."""
    config_file = _zenoh_config(args)
    try:
        session = open_client(args.connect, config_file)
        try:
            names = robots(session, timeout_s=args.timeout)
        finally:
            session.close()
    except ClientError as exc:
        return _failed("robots", args, exc)
    for name in names:
        print(name)
    return EXIT_OK


def cmd_robot_status(args: argparse.Namespace) -> int:
    """Ask the service for its status and print it (lines, or the reply's JSON)."""

    def body(robot: Robot) -> int:
        status = robot.status()
        if args.json:
            print(status.model_dump_json())
        else:
            print("\n".join(status_lines(status)))
        return EXIT_OK

    return _with_robot("robot-status", args, body)


def add_client_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx goto`, `cancel`, `motors`, `initial-pose`, `robots` and
    `robot-status`."""
    goto = sub.add_parser(
        "goto", help="send a navigation goal to p2dx serve and wait for its result",
        description="Send a goal to p2dx serve; show its progress on stderr and print its "
                    "result. Exit 0 when the goal is reached, 1 for any other outcome or no "
                    "answer, 2 when refused, 130 on Ctrl-C (the goal is canceled).",
        epilog="A goal with a negative X is given with --goal: p2dx goto --goal -1.5,2")
    goto.add_argument("target", metavar="PLACE|X,Y[,TH]", nargs="?",
                      help="a place of the service's map, or X,Y (m) with an optional heading "
                           "TH (deg) in the service's frame")
    goto.add_argument("--goal", metavar="X,Y[,TH]",
                      help="the goal as an option, for negative values (as p2dx run --goal)")
    goto.add_argument("--no-wait", action="store_true",
                      help="print the goal's id once accepted and exit")
    goto.add_argument("--quiet", action="store_true", help="no progress line")
    add_client_args(goto)
    goto.set_defaults(func=cmd_goto)

    cancel = sub.add_parser("cancel", help="cancel the active navigation goal of p2dx serve")
    cancel.add_argument("--goal-id", metavar="ID", help="cancel only this goal")
    add_client_args(cancel)
    cancel.set_defaults(func=cmd_cancel)

    motors = sub.add_parser("motors", help="switch the motors on or off through p2dx serve")
    motors.add_argument("state", choices=("on", "off"))
    add_client_args(motors, timeout_s=10.0)
    motors.set_defaults(func=cmd_motors)

    pose = sub.add_parser(
        "initial-pose", help="tell p2dx serve where the robot is on its map (RViz's 2D Pose "
                             "Estimate): its localization starts again there",
        epilog="Negative values: p2dx initial-pose -- -2.8,-2.9,-92")
    pose.add_argument("pose", metavar="X,Y[,TH]", help="m, m, deg in the map frame")
    pose.add_argument("--std-xy", type=float, default=0.25, metavar="M",
                      help="how sure: 1 sigma of the position (m, default 0.25)")
    pose.add_argument("--std-th", type=float, default=10.0, metavar="DEG",
                      help="1 sigma of the heading (deg, default 10)")
    add_client_args(pose)
    pose.set_defaults(func=cmd_initial_pose)

    rob = sub.add_parser("robots", help="list the robots whose p2dx serve is connected")
    add_client_args(rob, timeout_s=1.0, robot=False)
    rob.set_defaults(func=cmd_robots)

    status = sub.add_parser("robot-status", help="print the status of p2dx serve and its robot")
    status.add_argument("--json", action="store_true", help="the reply's JSON")
    add_client_args(status)
    status.set_defaults(func=cmd_robot_status)
