"""The client's view of one robot served by ``p2dx serve``: queries, streams, goals, teleop.

Everything a Robot opens (its session unless one was given, subscribers, goal handles, the
teleop thread) is closed by :meth:`Robot.close`.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TypeVar

import zenoh
from pydantic import BaseModel

from p2dx_client.errors import ClientError, NoReply, Refused
from p2dx_client.goal import GoalHandle, send_goal
from p2dx_client.query import ask
from p2dx_client.session import open_client
from p2dx_client.stream import Stream, subscribe
from p2dx_client.teleop import CmdVelStreamer
from p2dx_interface import (
    InitialPoseInput,
    InitialPoseReply,
    MotorsInput,
    MotorsReply,
    NavCancelInput,
    NavCancelReply,
    NavGoalInput,
    NavResultPayload,
    NavResultQuery,
    StatePayload,
    StatusInput,
    StatusReply,
    TelemetryConfigError,
    keys,
)

__all__ = ["Robot", "Target", "goal_request", "robots"]

M = TypeVar("M", bound=BaseModel)

#: a goal: a place of the service's map, or (x_m, y_m) or (x_m, y_m, th_deg)
Target = str | tuple[float, float] | tuple[float, float, float]


def goal_request(target: Target, th_deg: float | None = None) -> NavGoalInput:
    """The NavGoalInput for ``target`` (a place name, or metres and degrees in the service's
    frame); ``th_deg`` sets the heading of an (x, y) goal. Raises ValueError for a heading
    given twice or with a place, and pydantic's ValidationError (a ValueError) for values
    out of range or not finite."""
    if isinstance(target, str):
        if th_deg is not None:
            raise ValueError("a place goal takes its heading from the map: give no th_deg")
        return NavGoalInput(place=target)
    if len(target) == 3:
        if th_deg is not None:
            raise ValueError("the heading is given twice (target and th_deg)")
        th_deg = target[2]
    elif len(target) != 2:
        raise ValueError(f"a goal is (x_m, y_m) or (x_m, y_m, th_deg), got {target!r}")
    return NavGoalInput(x=float(target[0]), y=float(target[1]),
                        th=None if th_deg is None else float(th_deg))


class Robot:
    """A client of robot ``name`` served by ``p2dx serve``.

    connect: Zenoh endpoints (default ``tcp/127.0.0.1:7447``); config_file: a Zenoh JSON5
    file instead (see p2dx_client.session); session: an open session to use (not closed by
    :meth:`close`); timeout_s: how long a query waits for its answer (s) unless the call says
    otherwise; teleop_rate_hz: the rate :meth:`teleop` streams at.
    Raises ClientError for a bad name or when the session cannot be opened.
    """

    def __init__(self, name: str = "p2dx", connect: Sequence[str] | None = None,
                 config_file: str | Path | None = None, session: zenoh.Session | None = None,
                 timeout_s: float = 5.0, teleop_rate_hz: float = 10.0) -> None:
        try:
            keys.validate_robot_name(name)
        except TelemetryConfigError as exc:
            raise ClientError(str(exc)) from exc
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0 s, got {timeout_s}")
        self.name = name
        self.timeout_s = timeout_s
        self._teleop_rate_hz = teleop_rate_hz
        self._owns_session = session is None
        self._session = open_client(connect, config_file) if session is None else session
        self._lock = threading.Lock()
        self._streams: set[Stream[StatePayload]] = set()
        self._goals: set[GoalHandle] = set()
        self._streamer: CmdVelStreamer | None = None
        self._closed = False

    @property
    def session(self) -> zenoh.Session:
        """The Zenoh session the robot is reached through."""
        return self._session

    def key(self, suffix: str) -> str:
        """``p2dx/<name>/<suffix>``."""
        return keys.key_for(self.name, suffix)

    def _check_open(self) -> None:
        if self._closed:
            raise ClientError(f"robot {self.name}: the client is closed")

    def _ask(self, suffix: str, request: BaseModel, model: type[M],
             timeout_s: float | None) -> M:
        self._check_open()
        return ask(self._session, self.key(suffix), request, model,
                   self.timeout_s if timeout_s is None else timeout_s)

    # -- publications --------------------------------------------------------------------------

    def states(self, capacity: int = 16) -> Stream[StatePayload]:
        """The robot's states (one per SIP, about 10 Hz) from now on, as a closable iterator
        keeping the newest ``capacity`` when read slowly."""
        self._check_open()
        holder: list[Stream[StatePayload]] = []

        def forget() -> None:
            with self._lock:
                self._streams.difference_update(holder)

        stream = subscribe(self._session, self.key(keys.STATE), StatePayload, capacity, forget)
        holder.append(stream)
        with self._lock:
            self._streams.add(stream)
        return stream

    def state(self, timeout_s: float | None = None) -> StatePayload:
        """The next state published (pose mm/rad, speeds mm/s and deg/s, battery V), waiting
        up to ``timeout_s`` seconds. Raises NoReply when none arrives."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        with self.states(capacity=1) as stream:
            state = stream.get(timeout)
        if state is None:
            raise NoReply(self.key(keys.STATE), timeout, "state")
        return state

    # -- queries -------------------------------------------------------------------------------

    def status(self, timeout_s: float | None = None) -> StatusReply:
        """The service's status: link, mode, pose, battery, active goal, counters."""
        return self._ask(keys.STATUS, StatusInput(), StatusReply, timeout_s)

    def motors(self, on: bool, timeout_s: float = 10.0) -> MotorsReply:
        """Switch the motors on or off; the service answers once the SIPs show it (up to about
        5 s). Raises Refused (kind ``refused``, the service's reason) when ``ok`` is false."""
        reply = self._ask(keys.MOTORS, MotorsInput(enable=on), MotorsReply, timeout_s)
        if not reply.ok:
            raise Refused(self.key(keys.MOTORS), "refused",
                          reply.reason or f"motors still {'off' if on else 'on'}", reply)
        return reply

    def initial_pose(self, x_m: float, y_m: float, th_deg: float, std_xy_m: float = 0.25,
                     std_th_deg: float = 10.0,
                     timeout_s: float | None = None) -> InitialPoseReply:
        """Tell the service where the robot is on its map (m, m, deg, give or take the
        standard deviations): localization starts again there. Raises Refused (the service's
        reason) when it cannot (localization off, link down), ValueError for values out of
        InitialPoseInput's range."""
        request = InitialPoseInput(x=x_m, y=y_m, th=th_deg, std_xy_m=std_xy_m,
                                   std_th_deg=std_th_deg)
        reply = self._ask(keys.INITIAL_POSE, request, InitialPoseReply, timeout_s)
        if not reply.ok:
            raise Refused(self.key(keys.INITIAL_POSE), "refused", reply.reason, reply)
        return reply

    def goto(self, target: Target, th_deg: float | None = None,
             timeout_s: float | None = None) -> GoalHandle:
        """Send a navigation goal (see :func:`goal_request`) and return its handle.

        Raises Refused (the service's reason) when the goal is not accepted, NoReply when
        nobody answers within ``timeout_s``, ValueError for a target that is not a goal.
        """
        self._check_open()
        request = goal_request(target, th_deg)
        handle = GoalHandle(self._session, self.name, self.cancel, self._fetch_result,
                            on_close=self._forget_goal)
        with self._lock:
            self._goals.add(handle)
        return send_goal(handle, self._session, request,
                         self.timeout_s if timeout_s is None else timeout_s)

    def _forget_goal(self, handle: GoalHandle) -> None:
        with self._lock:
            self._goals.discard(handle)

    def _fetch_result(self, goal_id: str) -> NavResultPayload:
        return self.result(goal_id)

    def cancel(self, goal_id: str | None = None, timeout_s: float | None = None) -> NavCancelReply:
        """Cancel goal ``goal_id`` (None: the active goal); ``canceled`` is null when nothing
        matched, with the service's reason."""
        return self._ask(keys.NAV_CANCEL, NavCancelInput(goal_id=goal_id), NavCancelReply,
                         timeout_s)

    def result(self, goal_id: str, timeout_s: float | None = None) -> NavResultPayload:
        """The result of goal ``goal_id``. Raises Refused kind ``active`` while it runs and
        ``unknown_goal`` for an id the service does not know."""
        return self._ask(keys.NAV_RESULT, NavResultQuery(goal_id=goal_id), NavResultPayload,
                         timeout_s)

    # -- teleop --------------------------------------------------------------------------------

    def teleop(self, v_mm_s: float, w_deg_s: float) -> None:
        """Drive by hand: stream ``v_mm_s`` (mm/s forward) and ``w_deg_s`` (deg/s
        counter-clockwise) on ``cmd_vel`` at the teleop rate until :meth:`teleop_stop` or
        :meth:`close`. Raises ValueError for speeds out of CmdVelInput's range."""
        self._check_open()
        with self._lock:
            if self._streamer is None:
                self._streamer = CmdVelStreamer(self._session, self.key(keys.CMD_VEL),
                                                self._teleop_rate_hz)
            streamer = self._streamer
        streamer.set(v_mm_s, w_deg_s)

    @property
    def teleop_streaming(self) -> bool:
        """True while teleop speeds are being streamed."""
        return self._streamer is not None and self._streamer.streaming

    def teleop_stop(self) -> None:
        """Send one zero command, after which nothing more is streamed."""
        self._check_open()
        with self._lock:
            if self._streamer is None:
                self._streamer = CmdVelStreamer(self._session, self.key(keys.CMD_VEL),
                                                self._teleop_rate_hz)
            streamer = self._streamer
        streamer.stop(send_zero=True)

    # -- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop teleop (one zero command if it was streaming), close every stream and goal
        handle, and the session if the Robot opened it. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            streamer, self._streamer = self._streamer, None
            streams, goals = list(self._streams), list(self._goals)
        if streamer is not None:
            streamer.close()
        for stream in streams:
            stream.close()
        for goal in goals:
            goal.close()
        if self._owns_session:
            self._session.close()

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Robot(name={self.name!r}, closed={self._closed})"


def robots(session_or_connect: zenoh.Session | Sequence[str] | None = None,
           timeout_s: float = 1.0) -> list[str]:
    """Sorted names of the robots whose ``p2dx/<robot>/alive`` token is live (a service
    connected to its robot). session_or_connect: an open session, or endpoints to open a
    client session on for the call (None: ``tcp/127.0.0.1:7447``); timeout_s: how long to
    wait for the tokens (s). Raises ClientError when the session cannot be opened."""
    if isinstance(session_or_connect, zenoh.Session):
        return _alive_names(session_or_connect, timeout_s)
    session = open_client(session_or_connect)
    try:
        return _alive_names(session, timeout_s)
    finally:
        session.close()


def _alive_names(session: zenoh.Session, timeout_s: float) -> list[str]:
    names: set[str] = set()
    try:
        for reply in session.liveliness().get(keys.key_for("*", keys.ALIVE), timeout=timeout_s):
            sample = reply.ok
            if sample is not None:
                name = keys.robot_of(str(sample.key_expr))
                if name is not None:
                    names.add(name)
    except zenoh.ZError as exc:
        raise ClientError(f"cannot query liveliness of {keys.key_for('*', keys.ALIVE)}: {exc}") \
            from exc
    return sorted(names)
