"""`p2dx teleop`: drive the robot of `p2dx serve` from the keyboard (curses).

The keys step the speeds (:func:`next_speeds`, a pure table lookup); Robot.teleop streams
them at 10 Hz, so when this program dies the service's deadman stops the robot. The screen
shows the commanded speeds and, from the state stream, the robot's pose, speeds, battery,
mode and nearest sonar range. The curses part is only the loop that reads keys and draws.
"""

from __future__ import annotations

import argparse
import curses
import math
import sys
from dataclasses import dataclass

from fusion_runtime.cli.clients import add_client_args, open_robot
from fusion_runtime.cli.common import install_sigterm
from p2dx_client import ClientError, Robot, Stream
from p2dx_interface import StatePayload
from p2dx_interface.control import V_LIMIT_MM_S, W_LIMIT_DEG_S

__all__ = ["TeleopLimits", "KEY_STEPS", "next_speeds", "key_name", "screen_lines",
           "add_teleop_parser"]


@dataclass(frozen=True, slots=True)
class TeleopLimits:
    """Speed steps per key press and the clamps: mm/s and deg/s (counter-clockwise)."""

    v_step_mm_s: float = 50.0
    w_step_deg_s: float = 10.0
    v_max_mm_s: float = 600.0
    w_max_deg_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("v_step_mm_s", "w_step_deg_s", "v_max_mm_s", "w_max_deg_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"teleop {name} must be > 0, got {value}")
        if self.v_max_mm_s > V_LIMIT_MM_S or self.w_max_deg_s > W_LIMIT_DEG_S:
            raise ValueError(f"teleop limits must be within {V_LIMIT_MM_S:g} mm/s and "
                             f"{W_LIMIT_DEG_S:g} deg/s")


#: key -> (steps of v, steps of w); left turns counter-clockwise (positive w)
KEY_STEPS: dict[str, tuple[int, int]] = {
    "up": (1, 0),
    "down": (-1, 0),
    "left": (0, 1),
    "right": (0, -1),
}
STOP_KEYS = frozenset({"space"})
QUIT_KEYS = frozenset({"q"})


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def next_speeds(key: str | None, v_mm_s: float, w_deg_s: float,
                limits: TeleopLimits) -> tuple[float, float] | None:
    """The speeds after ``key`` (a :func:`key_name`): a step clamped to the limits, zero for
    space, None for quit; any other key (or None) leaves them as they are."""
    if key in QUIT_KEYS:
        return None
    if key in STOP_KEYS:
        return 0.0, 0.0
    steps = KEY_STEPS.get(key or "")
    if steps is None:
        return v_mm_s, w_deg_s
    return (_clamp(v_mm_s + steps[0] * limits.v_step_mm_s, limits.v_max_mm_s),
            _clamp(w_deg_s + steps[1] * limits.w_step_deg_s, limits.w_max_deg_s))


def key_name(code: int) -> str | None:
    """The name of a curses key code (``up``, ``space``, ``q``, ...), None for no key (-1)."""
    names = {curses.KEY_UP: "up", curses.KEY_DOWN: "down", curses.KEY_LEFT: "left",
             curses.KEY_RIGHT: "right", ord(" "): "space", ord("q"): "q", ord("Q"): "q"}
    if code < 0:
        return None
    return names.get(code, "other")


def screen_lines(v_mm_s: float, w_deg_s: float, state: StatePayload | None,
                 limits: TeleopLimits, streaming: bool) -> list[str]:
    """What the screen shows: the commanded speeds, then the latest state (or that none came)."""
    lines = [
        f"p2dx teleop   up/down speed ±{limits.v_step_mm_s:g} mm/s   left/right turn "
        f"±{limits.w_step_deg_s:g} deg/s   space stop   q quit",
        "",
        f"command   v {v_mm_s:+6.0f} mm/s   w {w_deg_s:+5.0f} deg/s   "
        f"({'streaming' if streaming else 'not streaming yet'})",
    ]
    if state is None:
        lines.append("robot     no state received yet")
        return lines
    echoes = [r for r in state.sonar_mm if r is not None]
    nearest = f"{min(echoes):.0f} mm" if echoes else "no echo"
    stall = "  STALL" if state.stall_left or state.stall_right else ""
    lines += [
        f"pose      x {state.x_mm / 1000:+8.3f} m   y {state.y_mm / 1000:+8.3f} m   "
        f"th {math.degrees(state.th_rad):+7.1f} deg   ({state.frame})",
        f"speeds    v {state.v_mm_s:+6.0f} mm/s   w {state.w_deg_s:+5.0f} deg/s{stall}",
        f"battery   {state.battery_v:.1f} V   motors {'on' if state.motors_enabled else 'off'}"
        f"   mode {state.mode}",
        f"sonar     nearest {nearest}",
    ]
    return lines


def _draw(screen: curses.window, lines: list[str]) -> None:
    screen.erase()
    height, width = screen.getmaxyx()
    for row, line in enumerate(lines[:height]):
        try:
            screen.addnstr(row, 0, line, max(0, width - 1))
        except curses.error:  # a terminal too small for the line
            pass
    screen.refresh()


def _loop(screen: curses.window, robot: Robot, states: Stream[StatePayload],
          limits: TeleopLimits) -> int:
    curses.curs_set(0)
    screen.keypad(True)
    screen.timeout(100)  # ms: the screen refreshes at least this often
    v, w = 0.0, 0.0
    state: StatePayload | None = None
    while True:
        state = states.latest() or state
        _draw(screen, screen_lines(v, w, state, limits, robot.teleop_streaming))
        key = key_name(screen.getch())
        speeds = next_speeds(key, v, w, limits)
        if speeds is None:
            robot.teleop_stop()
            return 0
        if key in KEY_STEPS or key in STOP_KEYS:
            v, w = speeds
            robot.teleop(v, w)


def cmd_teleop(args: argparse.Namespace) -> int:
    """Open the robot, run the keyboard loop, and stop the robot on any way out."""
    try:
        limits = TeleopLimits(args.v_step, args.w_step, args.v_max, args.w_max)
    except ValueError as exc:
        print(f"p2dx teleop: {exc}", file=sys.stderr)
        return 2
    if not sys.stdin.isatty():
        print("p2dx teleop: needs a terminal (stdin is not a tty)", file=sys.stderr)
        return 2
    install_sigterm()
    try:
        robot = open_robot(args)
    except ClientError as exc:
        hint = " (is p2dx serve running?)" if "cannot connect" in str(exc) else ""
        print(f"p2dx teleop: {exc}{hint}", file=sys.stderr)
        return 1
    with robot, robot.states(capacity=4) as states:
        try:
            return int(curses.wrapper(_loop, robot, states, limits))
        except KeyboardInterrupt:
            robot.teleop_stop()
            return 130
        except ClientError as exc:
            print(f"p2dx teleop: {exc}", file=sys.stderr)
            return 1


def add_teleop_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx teleop`."""
    tel = sub.add_parser(
        "teleop", help="drive the robot of p2dx serve from the keyboard",
        description="Arrow keys step the speeds (up/down forward speed, left/right turn), "
                    "space stops, q quits. The speeds are streamed at 10 Hz: if this program "
                    "dies, the service stops the robot within its teleop timeout.")
    tel.add_argument("--v-step", type=float, default=50.0, metavar="MM_S",
                     help="speed step per key press (default 50 mm/s)")
    tel.add_argument("--w-step", type=float, default=10.0, metavar="DEG_S",
                     help="turn-rate step per key press (default 10 deg/s)")
    tel.add_argument("--v-max", type=float, default=600.0, metavar="MM_S",
                     help="largest speed either way (default 600 mm/s)")
    tel.add_argument("--w-max", type=float, default=60.0, metavar="DEG_S",
                     help="largest turn rate either way (default 60 deg/s)")
    add_client_args(tel)
    tel.set_defaults(func=cmd_teleop)
