"""A fake ``p2dx serve`` on a real Zenoh session: the queryables answer with valid reply
models, ``cmd_vel`` is recorded with arrival times, feedback and results are published on a
schedule, and the ``alive`` token can be declared and undeclared."""

from __future__ import annotations

import heapq
import itertools
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from p2dx_interface import (
    CmdVelInput,
    ErrorReply,
    MotorsInput,
    MotorsReply,
    NavCancelInput,
    NavCancelReply,
    NavFeedbackPayload,
    NavGoalInput,
    NavGoalReply,
    NavResultPayload,
    NavResultQuery,
    StatePayload,
    StatusReply,
    keys,
)
from tests.support.emulated import free_port

__all__ = ["Plan", "FakeService", "peer_config", "client_session"]


def peer_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """A peer on loopback with multicast scouting off."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def client_session(endpoint: str) -> zenoh.Session:
    """A Zenoh client of ``endpoint``, multicast off (what the tests hand to Robot)."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


@dataclass(frozen=True)
class Plan:
    """How the fake treats a goal to a place of this name (x, y goals use plan ``"xy"``).

    accept/reason: the goal reply; outcome/message/error_m: the result; feedback: feedback
    payloads before the result, ``period_s`` apart; publish: publish the result (else only
    the nav/result queryable has it); early: publish the result before replying to the goal;
    never: the goal never ends (only a cancel ends it).
    """

    accept: bool = True
    reason: str = ""
    outcome: str = "goal"
    message: str = "reached the goal"
    error_m: float | None = 0.08
    feedback: int = 3
    period_s: float = 0.05
    publish: bool = True
    early: bool = False
    never: bool = False
    route_m: float | None = 12.3


DEFAULT_PLANS: dict[str, Plan] = {
    "xy": Plan(route_m=None),
    "dock": Plan(),
    "stuck": Plan(outcome="no_progress", message="no progress for 20 s", error_m=1.9),
    "nowhere": Plan(accept=False, reason="no place named 'nowhere' in the map"),
    "quiet": Plan(publish=False, feedback=0),
    "fast": Plan(early=True, feedback=0),
    "long": Plan(never=True, feedback=1000, period_s=0.05),
}


class FakeService:
    """The service side of robot ``robot`` on its own loopback port (``endpoint``)."""

    def __init__(self, robot: str = "p2dx", alive: bool = True) -> None:
        self.robot = robot
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.plans = dict(DEFAULT_PLANS)
        self.motors_refusal: str | None = None
        self.mute: set[str] = set()  # suffixes whose queries are held, never answered
        self.cmd_vel: list[tuple[float, CmdVelInput]] = []
        self.cmd_vel_event = threading.Event()
        self.goals: list[NavGoalInput] = []
        self.cancels: list[NavCancelInput] = []
        self.goal_event = threading.Event()
        self.cancel_event = threading.Event()
        self.results: dict[str, NavResultPayload] = {}
        self._lock = threading.Lock()
        self._held: list[zenoh.Query] = []
        self._count = 0
        self._active: str | None = None
        self._jobs: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._jobs_cv = threading.Condition()
        self._stop = False
        self.session = zenoh.open(peer_config([self.endpoint], []))
        handlers: dict[str, Callable[[zenoh.Query], None]] = {
            keys.NAV_GOAL: self._on_goal, keys.NAV_CANCEL: self._on_cancel,
            keys.NAV_RESULT: self._on_result_query, keys.MOTORS: self._on_motors,
            keys.STATUS: self._on_status,
        }
        self._queryables = [self.session.declare_queryable(self.key(s), self._guard(s, h))
                            for s, h in handlers.items()]
        self._subscriber = self.session.declare_subscriber(self.key(keys.CMD_VEL), self._on_cmd_vel)
        self._token: zenoh.LivelinessToken | None = None
        if alive:
            self.declare_alive()
        self._worker = threading.Thread(target=self._work, name="fake-service", daemon=True)
        self._worker.start()

    def key(self, suffix: str) -> str:
        return keys.key_for(self.robot, suffix)

    # -- liveliness ----------------------------------------------------------------------------

    def declare_alive(self) -> None:
        self._token = self.session.liveliness().declare_token(self.key(keys.ALIVE))

    def undeclare_alive(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    # -- publications --------------------------------------------------------------------------

    def publish(self, suffix: str, model: StatePayload | NavFeedbackPayload | NavResultPayload) -> None:
        self.session.put(self.key(suffix), model.model_dump_json().encode())

    def state(self, **fields: object) -> StatePayload:
        base: dict[str, object] = dict(
            robot=self.robot, t=1.0, x_mm=1200.0, y_mm=-300.0, th_rad=0.5, v_mm_s=100.0,
            w_deg_s=5.0, left_mm_s=95.0, right_mm_s=105.0, battery_v=12.4, stall_left=False,
            stall_right=False, motors_enabled=True, sonar_mm=[None, 850.0, 420.0] + [None] * 13,
            mode="teleop", frame="odometry")
        base.update(fields)
        return StatePayload.model_validate(base)

    def feedback(self, goal_id: str, i: int) -> NavFeedbackPayload:
        return NavFeedbackPayload(robot=self.robot, t=0.1 * i, goal_id=goal_id, x_mm=100.0 * i,
                                  y_mm=0.0, th_rad=0.0, distance_remaining_m=max(0.0, 3.0 - 0.1 * i),
                                  navigation_time_s=0.1 * i,
                                  estimated_time_remaining_s=None if i == 0 else 10.0 - 0.1 * i,
                                  recoveries=0)

    def result(self, goal_id: str, plan: Plan, outcome: str | None = None) -> NavResultPayload:
        return NavResultPayload.model_validate(dict(
            robot=self.robot, t=23.4, goal_id=goal_id, outcome=outcome or plan.outcome,
            message="canceled by a client" if outcome == "canceled" else plan.message,
            x_mm=2000.0, y_mm=1500.0, th_rad=0.0, goal={"x": 2.0, "y": 1.5},
            error_m=plan.error_m, navigation_time_s=23.4, metrics={}, run_folder=None))

    # -- queryables ----------------------------------------------------------------------------

    def _guard(self, suffix: str, handler: Callable[[zenoh.Query], None]
               ) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            if suffix in self.mute:
                with self._lock:
                    self._held.append(query)  # never answered: the client's get times out
                return
            handler(query)
        return on_query

    def _reply(self, query: zenoh.Query, model: object) -> None:
        query.reply(query.key_expr, model.model_dump_json().encode())  # type: ignore[attr-defined]

    def _reply_err(self, query: zenoh.Query, kind: str, reason: str) -> None:
        query.reply_err(ErrorReply(robot=self.robot, kind=kind, reason=reason)
                        .model_dump_json().encode())

    @staticmethod
    def _body(query: zenoh.Query) -> bytes:
        return query.payload.to_bytes() if query.payload is not None else b"{}"

    def _on_goal(self, query: zenoh.Query) -> None:
        goal = NavGoalInput.model_validate_json(self._body(query))
        plan = self.plans.get(goal.place or "xy")
        if plan is None:
            plan = Plan(accept=False, reason=f"no place named {goal.place!r} in the map")
        with self._lock:
            self.goals.append(goal)
            self._count += 1
            goal_id = f"g{self._count}"
        if not plan.accept:
            self._reply(query, NavGoalReply(robot=self.robot, goal_id=None, accepted=False,
                                            reason=plan.reason))
            self.goal_event.set()
            return
        with self._lock:
            preempted, self._active = self._active, goal_id
        if plan.early:
            self._finish(goal_id, plan)
        self._reply(query, NavGoalReply(robot=self.robot, goal_id=goal_id, accepted=True,
                                        preempted=preempted, route_m=plan.route_m))
        self.goal_event.set()
        if not plan.early:
            start = time.monotonic()
            for i in range(plan.feedback):
                self._schedule(start + i * plan.period_s, self._feedback_job(goal_id, i))
            if not plan.never:
                self._schedule(start + plan.feedback * plan.period_s,
                               lambda: self._finish(goal_id, plan))

    def _feedback_job(self, goal_id: str, i: int) -> Callable[[], None]:
        def job() -> None:
            if self._active == goal_id:
                self.publish(keys.NAV_FEEDBACK, self.feedback(goal_id, i))
        return job

    def _finish(self, goal_id: str, plan: Plan, outcome: str | None = None) -> None:
        result = self.result(goal_id, plan, outcome)
        with self._lock:
            if goal_id in self.results:
                return
            self.results[goal_id] = result
            if self._active == goal_id:
                self._active = None
        if plan.publish:
            self.publish(keys.NAV_RESULT, result)

    def _on_cancel(self, query: zenoh.Query) -> None:
        request = NavCancelInput.model_validate_json(self._body(query))
        with self._lock:
            self.cancels.append(request)
            active = self._active
        self.cancel_event.set()
        if active is None or (request.goal_id is not None and request.goal_id != active):
            self._reply(query, NavCancelReply(robot=self.robot, canceled=None,
                                              reason="no such active goal"))
            return
        self._finish(active, Plan(), "canceled")
        self._reply(query, NavCancelReply(robot=self.robot, canceled=active))

    def _on_result_query(self, query: zenoh.Query) -> None:
        request = NavResultQuery.model_validate_json(self._body(query))
        with self._lock:
            result = self.results.get(request.goal_id)
            active = self._active == request.goal_id
        if result is not None:
            self._reply(query, result)
        elif active:
            self._reply_err(query, "active", f"goal {request.goal_id} has no result yet")
        else:
            self._reply_err(query, "unknown_goal", f"no goal {request.goal_id}")

    def _on_motors(self, query: zenoh.Query) -> None:
        request = MotorsInput.model_validate_json(self._body(query))
        ok = self.motors_refusal is None
        self._reply(query, MotorsReply(robot=self.robot, enable=request.enable, ok=ok,
                                       motors_enabled=request.enable if ok else not request.enable,
                                       tries=1 if ok else 3, reason=self.motors_refusal or ""))

    def _on_status(self, query: zenoh.Query) -> None:
        self._reply(query, StatusReply(
            robot=self.robot, link="connected", mode="idle", frame="odometry", uptime_s=40.0,
            connected_s=12.5, x_mm=1234.0, y_mm=-500.0, th_rad=0.2094, battery_v=12.6,
            battery="ok", motors_enabled=True, active_goal=self._active, unobserved_mm=0.0,
            counters={"goals": self._count, "rejected_inputs": 0}))

    def _on_cmd_vel(self, sample: zenoh.Sample) -> None:
        command = CmdVelInput.model_validate_json(sample.payload.to_bytes())
        with self._lock:
            self.cmd_vel.append((time.monotonic(), command))
        self.cmd_vel_event.set()

    def commands(self) -> list[tuple[float, CmdVelInput]]:
        with self._lock:
            return list(self.cmd_vel)

    # -- the worker ----------------------------------------------------------------------------

    def _schedule(self, when: float, job: Callable[[], None]) -> None:
        with self._jobs_cv:
            heapq.heappush(self._jobs, (when, next(self._seq), job))
            self._jobs_cv.notify()

    def _work(self) -> None:
        with self._jobs_cv:
            while not self._stop:
                if not self._jobs:
                    self._jobs_cv.wait()
                    continue
                wait_s = self._jobs[0][0] - time.monotonic()
                if wait_s > 0.0:
                    self._jobs_cv.wait(wait_s)
                    continue
                _, _, job = heapq.heappop(self._jobs)
                self._jobs_cv.release()
                try:
                    job()
                finally:
                    self._jobs_cv.acquire()

    def close(self) -> None:
        with self._jobs_cv:
            self._stop = True
            self._jobs_cv.notify()
        self._worker.join(timeout=5.0)
        with self._lock:
            self._held.clear()
        self.session.close()
