"""The Zenoh side of ``p2dx serve``'s commands: the ``cmd_vel`` subscriber and the ``nav/goal``,
``nav/cancel``, ``nav/result``, ``motors`` and ``status`` queryables.

Theory of operation: every input is validated here, on a Zenoh thread, with the models of
:mod:`p2dx_interface`; a bad one is answered with an error reply naming the field (queries) or
dropped (``cmd_vel``) and counted, and never reaches the loop. A valid request goes into a
bounded inbox that the service loop drains once per SIP (``poll``). A query waits for the
loop's answer on a small pool of worker threads (a motors request waits for the SIPs), so the
Zenoh threads are never held; a loop that does not answer within ``reply_timeout_s`` gets the
querier a ``busy`` error. ``status`` and ``nav/result`` are answered from the service's own
thread-safe readers, without the loop.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh
from pydantic import BaseModel

from fusion_runtime.records import (
    CancelRequest,
    CmdVelRequest,
    InitialPoseRequest,
    MotorsRequest,
    NavGoalRequest,
    NavResultSample,
    Reply,
    ServiceRequest,
)
from fusion_runtime.telemetry.schema import json_safe, nav_result_payload
from p2dx_interface import keys
from p2dx_interface.control import (
    CmdVelInput,
    ErrorReply,
    InitialPoseInput,
    MotorsInput,
    StatusReply,
)
from p2dx_interface.errors import PayloadError
from p2dx_interface.keys import key_for, validate_robot_name
from p2dx_interface.nav import NavCancelInput, NavGoalInput, NavResultQuery
from p2dx_interface.validate import REPLIES, REQUESTS, validate_model
from p2dx_records.inbox import Inbox

__all__ = ["ServiceInterface"]

_log = logging.getLogger(__name__)

_WORKERS = 4  # queries answered at once (a motors request can wait seconds for its SIPs)


class ServiceInterface:
    """Declares the service's inputs on ``session`` for ``robot``.

    Args:
        session: an open Zenoh session (not closed by close()).
        robot: the robot name of the keys.
        status: the status query's answer (called on a worker thread).
        result: the result of an ended goal by id, or None (called on a worker thread).
        known_goal: whether a goal id was handed out by this service.
        inbox_size: requests held for the loop at most; more are refused as ``busy``.
        max_payload_bytes, goal_bound_m: input limits (bytes; metres for |x|, |y|).
        reply_timeout_s: how long a query waits for the loop (wall s).
    """

    def __init__(self, session: zenoh.Session, robot: str, *,
                 status: Callable[[], dict[str, Any]],
                 result: Callable[[str], NavResultSample | None],
                 known_goal: Callable[[str], bool],
                 inbox_size: int = 256, max_payload_bytes: int = 4096,
                 goal_bound_m: float = 1000.0, reply_timeout_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.robot = validate_robot_name(robot)
        self._session = session
        self._status = status
        self._result = result
        self._known_goal = known_goal
        self._inbox: Inbox[ServiceRequest] = Inbox(inbox_size)
        self._max = max_payload_bytes
        self._bound = goal_bound_m
        self._reply_timeout_s = reply_timeout_s
        self._clock = clock
        self._closed = False
        self._pool = ThreadPoolExecutor(_WORKERS, thread_name_prefix=f"serve-api-{robot}")
        self._declared: list[Any] = []
        try:
            self._declared.append(session.declare_subscriber(
                key_for(robot, keys.CMD_VEL), self._on_cmd_vel))
            for suffix in REQUESTS:
                self._declared.append(session.declare_queryable(
                    key_for(robot, suffix), self._on_query(suffix)))
        except Exception:
            self.close()
            raise

    # --- loop side ---------------------------------------------------------------------------
    def poll(self) -> list[ServiceRequest]:
        """The requests received since the last call, oldest first."""
        return self._inbox.drain()

    @property
    def rejected_total(self) -> int:
        """Inputs and queries refused before they reached the loop."""
        return self._inbox.rejected_total

    @property
    def rejected(self) -> dict[str, int]:
        """Refusals by kind (oversized, json, schema, busy, ...)."""
        return self._inbox.rejected

    # --- Zenoh side --------------------------------------------------------------------------
    def _count(self, kind: str, message: str) -> None:
        if self._inbox.refuse(kind) == 1:
            _log.warning("p2dx serve refused an input (%s, logged once per kind): %s", kind,
                         message)

    def _push(self, req: ServiceRequest) -> bool:
        return self._inbox.push(req)

    def _on_cmd_vel(self, sample: zenoh.Sample) -> None:
        try:
            model = validate_model(CmdVelInput, keys.CMD_VEL, sample.payload.to_bytes(),
                                   max_payload_bytes=self._max)
        except PayloadError as exc:
            self._count(exc.kind, f"{sample.key_expr}: {exc.reason}")
            return
        assert isinstance(model, CmdVelInput)
        if not self._push(CmdVelRequest(model.v_mm_s, model.w_deg_s, self._clock())):
            self._count("busy", f"{sample.key_expr}: the loop is not taking inputs")

    def _on_query(self, suffix: str) -> Callable[[zenoh.Query], None]:
        def handle(query: zenoh.Query) -> None:
            try:
                self._pool.submit(self._serve, suffix, query)
            except RuntimeError:  # the pool is shut down: the service is closing
                self._error(query, "closing", "the service is stopping")
                query.drop()

        return handle

    def _serve(self, suffix: str, query: zenoh.Query) -> None:
        try:
            self._answer(suffix, query)
        except Exception as exc:  # noqa: BLE001 - a query must never kill the worker
            _log.exception("p2dx serve: %s query failed", suffix)
            self._error(query, "internal", f"{type(exc).__name__}: {exc}")
        finally:
            query.drop()

    def _error(self, query: zenoh.Query, kind: str, reason: str) -> None:
        body = ErrorReply(robot=self.robot, kind=kind, reason=reason).model_dump_json()
        try:
            query.reply_err(body, encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError:
            pass  # the querier is gone

    def _ok(self, query: zenoh.Query, suffix: str, value: dict[str, Any] | BaseModel) -> None:
        model = value if isinstance(value, BaseModel) else REPLIES[suffix].model_validate(value)
        try:
            query.reply(query.key_expr, model.model_dump_json(),
                        encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError:
            pass

    def _answer(self, suffix: str, query: zenoh.Query) -> None:
        data = query.payload.to_bytes() if query.payload is not None else b"{}"
        try:
            model = validate_model(REQUESTS[suffix], suffix, data or b"{}",
                                   max_payload_bytes=self._max, goal_bound_m=self._bound)
        except PayloadError as exc:
            self._count(exc.kind, f"{query.key_expr}: {exc.reason}")
            self._error(query, exc.kind, f"{suffix}: {exc.reason}")
            return
        if isinstance(model, NavResultQuery):
            self._answer_result(query, model.goal_id)
            return
        if suffix == keys.STATUS:
            self._ok(query, suffix, StatusReply.model_validate(json_safe(self._status())))
            return
        reply = Reply()
        req: ServiceRequest
        if isinstance(model, NavGoalInput):
            req = NavGoalRequest(
                x_mm=model.x * 1000.0 if model.x is not None else None,
                y_mm=model.y * 1000.0 if model.y is not None else None,
                th_rad=math.radians(model.th) if model.th is not None else None,
                place=model.place, reply=reply)
        elif isinstance(model, NavCancelInput):
            req = CancelRequest(model.goal_id, reply)
        elif isinstance(model, MotorsInput):
            req = MotorsRequest(model.enable, reply)
        elif isinstance(model, InitialPoseInput):
            req = InitialPoseRequest(model.x * 1000.0, model.y * 1000.0, math.radians(model.th),
                                     model.std_xy_m * 1000.0, math.radians(model.std_th_deg),
                                     reply)
        else:
            self._error(query, "schema", f"{suffix}: not a request")
            return
        if not self._push(req):
            self._count("busy", f"{query.key_expr}: inbox full")
            self._error(query, "busy", "the service's inbox is full; try again")
            return
        answer = reply.wait(self._reply_timeout_s)
        if answer is None:
            self._count("busy", f"{query.key_expr}: no answer in {self._reply_timeout_s:g} s")
            self._error(query, "busy",
                        f"the service did not answer within {self._reply_timeout_s:g} s")
            return
        self._ok(query, suffix, answer)

    def _answer_result(self, query: zenoh.Query, goal_id: str) -> None:
        res = self._result(goal_id)
        if res is not None:
            self._ok(query, keys.NAV_RESULT, nav_result_payload(res, self.robot))
        elif self._known_goal(goal_id):
            self._error(query, "active", f"goal {goal_id} has no result yet")
        else:
            self._error(query, "unknown_goal", f"no goal {goal_id!r} (or no longer kept)")

    def close(self) -> None:
        """Undeclare everything and stop the workers (queries in flight get their answer or
        ``busy``). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._inbox.close()
        for entity in self._declared:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass
        self._declared.clear()
        self._pool.shutdown(wait=True, cancel_futures=False)
