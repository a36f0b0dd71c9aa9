"""Navigation goals of ``p2dx serve``: the goal request and its reply, the feedback of every
cycle, the one result of every accepted goal, and cancel.

Requests are in metres and degrees in the service's frame (the odometry at the first connect,
or the map's frame with ``--map``); published poses are mm and rad like the state's.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from p2dx_interface.control import Input, bounded
from p2dx_interface.telemetry import Payload

__all__ = ["NavGoalInput", "NavGoalReply", "NavFeedbackPayload", "NavResultPayload",
           "NavCancelInput", "NavCancelReply", "NavResultQuery", "NAV_OUTCOMES"]

#: how a navigation goal can end (``goal`` is the only success)
NAV_OUTCOMES = ("goal", "canceled", "preempted", "no_progress", "stalled", "motors_disabled",
                "link_lost", "timeout", "unreachable", "stopped", "interrupted")

NavOutcome = Literal["goal", "canceled", "preempted", "no_progress", "stalled",
                     "motors_disabled", "link_lost", "timeout", "unreachable", "stopped",
                     "interrupted"]


class NavGoalInput(Input):
    """``p2dx/<robot>/nav/goal`` query: ``{"x", "y"[, "th"]}`` (m, m, deg) or
    ``{"place": NAME}`` (a Goal, GoalWithHeading or Dock of the service's map)."""

    schema_: Literal["p2dx.nav_goal/1"] = Field(default="p2dx.nav_goal/1", alias="schema")
    x: float | None = Field(default=None, allow_inf_nan=False)
    y: float | None = Field(default=None, allow_inf_nan=False)
    th: float | None = Field(default=None, allow_inf_nan=False, ge=-360.0, le=360.0)
    place: str | None = Field(default=None, min_length=1, max_length=100)

    @field_validator("x", "y")
    @classmethod
    def _within_bound(cls, value: float | None, info: ValidationInfo) -> float | None:
        return bounded(value, info)

    @model_validator(mode="after")
    def _one_kind(self) -> NavGoalInput:
        if self.place is not None:
            if self.x is not None or self.y is not None or self.th is not None:
                raise ValueError("give either place or x, y[, th], not both")
        elif self.x is None or self.y is None:
            raise ValueError("give x and y (m), or place")
        return self


class NavGoalReply(Payload):
    """The answer to a goal: its id when accepted, else the reason it was refused."""

    schema_: Literal["p2dx.nav_goal_reply/1"] = Field(default="p2dx.nav_goal_reply/1",
                                                      alias="schema")
    robot: str
    goal_id: str | None
    accepted: bool
    reason: str = ""
    preempted: str | None = None  # the goal this one ended, if one was active
    route_m: float | None = None  # the planned route's length (m), with a map


class NavFeedbackPayload(Payload):
    """``p2dx/<robot>/nav/feedback``: every cycle of the active goal. Pose mm/rad; distance
    along the route (m); times in robot seconds since the goal started; the estimate is the
    distance left over the mean speed so far (null before the robot moved)."""

    schema_: Literal["p2dx.nav_feedback/1"] = Field(default="p2dx.nav_feedback/1",
                                                    alias="schema")
    robot: str
    t: float
    goal_id: str
    x_mm: float
    y_mm: float
    th_rad: float
    distance_remaining_m: float
    navigation_time_s: float
    estimated_time_remaining_s: float | None
    recoveries: int
    waypoint: int = -1


class NavResultPayload(Payload):
    """``p2dx/<robot>/nav/result``: how one accepted goal ended, once. Pose mm/rad (null if
    never seen), the goal as asked, its Table 3 metrics, and its run folder (null without
    ``--runs``)."""

    schema_: Literal["p2dx.nav_result/1"] = Field(default="p2dx.nav_result/1", alias="schema")
    robot: str
    t: float
    goal_id: str
    outcome: NavOutcome
    message: str
    x_mm: float | None
    y_mm: float | None
    th_rad: float | None
    goal: dict[str, Any]
    error_m: float | None
    navigation_time_s: float
    metrics: dict[str, Any]
    run_folder: str | None


class NavCancelInput(Input):
    """``p2dx/<robot>/nav/cancel`` query: ``{}`` (the active goal) or ``{"goal_id"}``."""

    schema_: Literal["p2dx.nav_cancel/1"] = Field(default="p2dx.nav_cancel/1", alias="schema")
    goal_id: str | None = Field(default=None, min_length=1, max_length=64)


class NavCancelReply(Payload):
    """What a cancel did: the goal it ended (null if nothing matched) and why not."""

    schema_: Literal["p2dx.nav_cancel_reply/1"] = Field(default="p2dx.nav_cancel_reply/1",
                                                        alias="schema")
    robot: str
    canceled: str | None
    reason: str = ""


class NavResultQuery(Input):
    """``p2dx/<robot>/nav/result`` query: ``{"goal_id"}``; the reply is that goal's
    NavResultPayload, or an error reply naming why there is none (unknown, still active)."""

    schema_: Literal["p2dx.nav_result_query/1"] = Field(default="p2dx.nav_result_query/1",
                                                        alias="schema")
    goal_id: str = Field(min_length=1, max_length=64)
