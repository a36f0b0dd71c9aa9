"""A navigation goal in flight: its reply, its feedback and its one result.

Theory of operation: :func:`send_goal` subscribes to ``nav/result`` and ``nav/feedback``
*before* it sends the goal, so a result published at once is not missed. Until the reply
names the goal's id, what arrives is kept by id; then only that id's payloads count. If no
result arrives, :meth:`GoalHandle.wait` asks the ``nav/result`` queryable by id every
``poll_s`` seconds (a result lost between publication and subscriber is then still found).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from functools import partial
from types import TracebackType

import zenoh

from p2dx_client.errors import BadReply, ClientError, NoReply, Refused
from p2dx_client.query import ask, parse
from p2dx_client.stream import Stream
from p2dx_interface import (
    NavCancelReply,
    NavFeedbackPayload,
    NavGoalInput,
    NavGoalReply,
    NavResultPayload,
    keys,
)

__all__ = ["GoalHandle", "send_goal"]

#: payloads of other goals kept while the reply is awaited (by goal id)
_EARLY_KEEP = 32


class GoalHandle:
    """One accepted navigation goal of robot ``robot`` (made by :func:`send_goal`).

    cancel: asks the service to cancel a goal id; fetch_result: queries ``nav/result`` for a
    goal id (raises Refused kind ``active`` while the goal runs); on_close: called once when
    the handle closes. Closing undeclares the handle's subscribers; the result stays.
    """

    def __init__(self, session: zenoh.Session, robot: str,
                 cancel: Callable[[str], NavCancelReply],
                 fetch_result: Callable[[str], NavResultPayload],
                 on_close: Callable[[GoalHandle], None] | None = None) -> None:
        self._robot = robot
        self._cancel = cancel
        self._fetch_result = fetch_result
        self._on_close = on_close
        self._cond = threading.Condition()
        self._reply: NavGoalReply | None = None
        self._result: NavResultPayload | None = None
        self._feedback: NavFeedbackPayload | None = None
        self._feedback_count = 0
        self._feedback_read = 0
        self._early_results: dict[str, NavResultPayload] = {}
        self._early_feedback: dict[str, NavFeedbackPayload] = {}
        self._streams: list[Stream[NavFeedbackPayload]] = []
        self._closed = False
        self._result_key = keys.key_for(robot, keys.NAV_RESULT)
        self._feedback_key = keys.key_for(robot, keys.NAV_FEEDBACK)
        self._subscribers: list[zenoh.Subscriber[None]] = []
        try:
            self._subscribers.append(session.declare_subscriber(self._result_key, self._on_result))
            self._subscribers.append(
                session.declare_subscriber(self._feedback_key, self._on_feedback))
        except zenoh.ZError as exc:
            self.close()
            raise ClientError(f"cannot subscribe to {self._result_key}: {exc}") from exc

    # -- what the subscribers hear (Zenoh's threads) ------------------------------------------

    def _on_result(self, sample: zenoh.Sample) -> None:
        try:
            result = parse(NavResultPayload, self._result_key, sample.payload.to_bytes())
        except BadReply:
            return
        self._take_result(result)

    def _take_result(self, result: NavResultPayload) -> None:
        with self._cond:
            if self._reply is None:
                if len(self._early_results) < _EARLY_KEEP:
                    self._early_results[result.goal_id] = result
                return
            if result.goal_id != self._reply.goal_id or self._result is not None:
                return
            self._result = result
            streams = list(self._streams)
            self._cond.notify_all()
        for stream in streams:  # feedback ends with the result
            stream.close()

    def _on_feedback(self, sample: zenoh.Sample) -> None:
        try:
            feedback = parse(NavFeedbackPayload, self._feedback_key, sample.payload.to_bytes())
        except BadReply:
            return
        with self._cond:
            if self._reply is None:
                if len(self._early_feedback) < _EARLY_KEEP or feedback.goal_id in self._early_feedback:
                    self._early_feedback[feedback.goal_id] = feedback
                return
            if feedback.goal_id != self._reply.goal_id or self._result is not None:
                return
            self._feedback = feedback
            self._feedback_count += 1
            streams = list(self._streams)
            self._cond.notify_all()
        for stream in streams:
            stream.push(feedback)

    def _bind(self, reply: NavGoalReply) -> None:
        """Take the accepted ``reply``: from now on only its goal id's payloads count."""
        with self._cond:
            self._reply = reply
            goal_id = reply.goal_id
            early = self._early_results.pop(goal_id, None) if goal_id is not None else None
            feedback = self._early_feedback.get(goal_id) if goal_id is not None else None
            self._early_results.clear()
            self._early_feedback.clear()
            if feedback is not None:
                self._feedback = feedback
                self._feedback_count += 1
        if early is not None:
            self._take_result(early)

    # -- the user's side -----------------------------------------------------------------------

    @property
    def goal_id(self) -> str:
        """The service's id of this goal."""
        if self._reply is None or self._reply.goal_id is None:
            raise ClientError("the goal has no id: it was not accepted")
        return self._reply.goal_id

    @property
    def reply(self) -> NavGoalReply:
        """The service's answer to the goal (``route_m``, ``preempted``)."""
        if self._reply is None:
            raise ClientError("the goal has no reply yet")
        return self._reply

    @property
    def done(self) -> bool:
        """True once the goal's result is known."""
        return self._result is not None

    @property
    def result(self) -> NavResultPayload | None:
        """The goal's result, or None while it runs."""
        return self._result

    def feedback(self, timeout_s: float = 0.0) -> NavFeedbackPayload | None:
        """The latest feedback not yet returned by this method, waiting up to ``timeout_s``
        seconds for one; None if none came in that time or the goal ended first."""
        with self._cond:
            self._cond.wait_for(lambda: self._feedback_count > self._feedback_read
                                or self._result is not None or self._closed, timeout_s)
            if self._feedback_count == self._feedback_read:
                return None
            self._feedback_read = self._feedback_count
            return self._feedback

    def feedbacks(self, capacity: int = 16) -> Stream[NavFeedbackPayload]:
        """Every feedback of this goal from now on, as an iterator that ends with the result
        (or when the handle closes); keeps the newest ``capacity`` when read slowly."""
        stream: Stream[NavFeedbackPayload] = Stream(capacity)
        with self._cond:
            if self._result is None and not self._closed:
                self._streams.append(stream)
                return stream
        stream.close()
        return stream

    def wait(self, timeout_s: float | None = None, *, poll_s: float = 2.0,
             on_feedback: Callable[[NavFeedbackPayload], None] | None = None) -> NavResultPayload:
        """Block until the goal's result and return it.

        timeout_s: give up after this many seconds (None: wait as long as the goal runs);
        poll_s: without a result for this long (s), ask the ``nav/result`` queryable by id;
        on_feedback: called in this thread with each new feedback while waiting.
        Raises NoReply at the timeout, Refused when the service no longer knows the goal
        (kind ``unknown_goal``), ClientError when the handle was closed first.
        """
        goal_id = self.goal_id
        now = time.monotonic()
        deadline = None if timeout_s is None else now + timeout_s
        next_poll = now + poll_s
        seen = self._feedback_count
        while True:
            wake = next_poll if deadline is None else min(next_poll, deadline)
            with self._cond:
                self._cond.wait_for(partial(self._ended_or_newer, seen if on_feedback else None),
                                    max(0.0, wake - time.monotonic()))
                result, closed = self._result, self._closed
                feedback, count = self._feedback, self._feedback_count
            if result is not None:
                self.close()
                return result
            if closed:
                raise ClientError(f"goal {goal_id}: the handle was closed before its result")
            if on_feedback is not None and count > seen and feedback is not None:
                seen = count
                on_feedback(feedback)
                continue
            now = time.monotonic()
            if now >= next_poll or (deadline is not None and now >= deadline):
                self._poll(goal_id)
                next_poll = time.monotonic() + poll_s
                if self._result is not None:
                    continue
            if deadline is not None and time.monotonic() >= deadline:
                raise NoReply(self._result_key, float(timeout_s or 0.0), f"result of goal {goal_id}")

    def _ended_or_newer(self, seen: int | None) -> bool:
        """True once the result is in or the handle closed, or (``seen`` not None) a feedback
        newer than the ``seen``-th arrived. Called with the condition held."""
        return (self._result is not None or self._closed
                or (seen is not None and self._feedback_count > seen))

    def _poll(self, goal_id: str) -> None:
        """Ask the queryable for the result; a running goal or a silent service is no news."""
        try:
            result = self._fetch_result(goal_id)
        except NoReply:
            return
        except Refused as exc:
            if exc.kind in ("active", "busy"):
                return
            raise
        self._take_result(result)

    def cancel(self) -> NavCancelReply:
        """Ask the service to cancel this goal; its result (``canceled``) follows."""
        return self._cancel(self.goal_id)

    def close(self) -> None:
        """Undeclare the subscribers and end the feedback streams. Idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            streams, self._streams = self._streams, []
            subscribers, self._subscribers = self._subscribers, []
            self._cond.notify_all()
        for subscriber in subscribers:
            subscriber.undeclare()
        for stream in streams:
            stream.close()
        if self._on_close is not None:
            self._on_close(self)

    def __enter__(self) -> GoalHandle:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        goal = self._reply.goal_id if self._reply is not None else None
        return f"GoalHandle(robot={self._robot!r}, goal_id={goal!r}, done={self.done})"


def send_goal(handle: GoalHandle, session: zenoh.Session, request: NavGoalInput,
              timeout_s: float) -> GoalHandle:
    """Send ``request`` on ``nav/goal`` with ``handle`` already listening, and bind the handle
    to the accepted goal. timeout_s: how long the service may take to answer (s).

    Raises Refused (kind ``refused``, the service's reason, ``reply``) when the goal is not
    accepted, and what :func:`p2dx_client.query.ask` raises; the handle is closed then.
    """
    key = keys.key_for(handle._robot, keys.NAV_GOAL)
    try:
        reply = ask(session, key, request, NavGoalReply, timeout_s)
        if not reply.accepted or reply.goal_id is None:
            raise Refused(key, "refused", reply.reason or "not accepted", reply)
    except BaseException:
        handle.close()
        raise
    handle._bind(reply)
    return handle
