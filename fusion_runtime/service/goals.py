"""Navigation goals of the service: ids, the active goal's mission (a ControlLoop driven one
SIP at a time), its run folder, its feedback, and the results kept for queries."""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion_runtime.loop import ControlLoop, RunResult, to_world
from fusion_runtime.records import NavFeedbackSample, NavResultSample
from fusion_runtime.report.run_folder import MetricsListener, RunFolderWriter
from fusion_runtime.safety import exit_code

__all__ = ["ActiveGoal", "GoalBook", "new_goal_id"]


def new_goal_id(n: int, tag: str) -> str:
    """The n-th goal of the service whose session tag is ``tag``: ``<tag>-<n>``."""
    return f"{tag}-{n}"


@dataclass(slots=True)
class ActiveGoal:
    """The goal being driven: its mission loop, what was asked, its run folder and metrics."""

    goal_id: str
    loop: ControlLoop
    asked: dict[str, Any]
    goal_mm: tuple[float, float]
    metrics: MetricsListener
    writer: RunFolderWriter | None
    run_dir: Path | None
    t_start: float  # service time at the start (s)
    start_left_mm: float  # distance left at the start (mm)
    ideal: dict[str, float] = field(default_factory=dict)

    def feedback(self, t: float) -> NavFeedbackSample:
        """This cycle's feedback at service time ``t`` (s)."""
        loop = self.loop
        x, y, th = to_world(loop.driver.state, loop.origin)  # type: ignore[arg-type]
        route = loop.route
        if route is not None:
            left = route.remaining_mm(x, y)
            waypoint = route.index
        else:
            left = math.hypot(self.goal_mm[0] - x, self.goal_mm[1] - y)
            waypoint = -1
        nav_t = t - self.t_start
        done = self.start_left_mm - left
        eta = left / (done / nav_t) if done > 0.0 and nav_t > 0.0 else math.nan
        recoveries = loop.safety.report.recoveries if loop.safety is not None else 0
        return NavFeedbackSample(t=t, goal_id=self.goal_id, x_mm=x, y_mm=y, th_rad=th,
                                 distance_remaining_m=left / 1000.0, navigation_time_s=nav_t,
                                 estimated_time_remaining_s=eta, recoveries=recoveries,
                                 waypoint=waypoint)

    def finish(self, result: RunResult, t: float) -> NavResultSample:
        """Close the mission with ``result`` at service time ``t``: metrics, run folder, and
        the goal's one result."""
        loop = self.loop
        loop.finish(result)
        snap = self.metrics.snapshot()
        snap.update(goal_reached=result.outcome == "goal", final_error_m=result.final_error_mm
                    / 1000.0, outcome=result.outcome, message=result.message,
                    exit_code=exit_code(result.outcome), mission_elapsed_s=result.elapsed_s,
                    safety=dict(result.safety), goal_id=self.goal_id)
        if self.ideal:
            snap["ideal"] = dict(self.ideal)
        if self.writer is not None:
            self.writer.finish(snap)
        st = loop.driver.state
        x, y, th = to_world(st, loop.origin) if st is not None else (math.nan,) * 3
        keep = ("elapsed_time_s", "total_distance_mm", "average_velocity_mm_s",
                "safety_mm", "smoothness_deg")
        return NavResultSample(
            t=t, goal_id=self.goal_id, outcome=result.outcome, message=result.message,
            x_mm=x, y_mm=y, th_rad=th, goal=dict(self.asked),
            error_m=result.final_error_mm / 1000.0, navigation_time_s=t - self.t_start,
            metrics={k: snap[k] for k in keep if k in snap},
            run_folder=str(self.run_dir) if self.run_dir is not None else None)


class GoalBook:
    """Goal ids and the results of ended goals, the last ``keep`` of them; ``result`` may be
    called from any thread (the query side)."""

    def __init__(self, keep: int) -> None:
        self.tag = secrets.token_hex(3)
        self._n = 0
        self._keep = keep
        self._lock = threading.Lock()
        self._results: OrderedDict[str, NavResultSample] = OrderedDict()
        self.accepted = 0
        self.refused = 0
        self.outcomes: dict[str, int] = {}
        self.active_id: str | None = None
        self.started_wall = time.time()

    def next_id(self) -> str:
        """A new goal id."""
        self._n += 1
        return new_goal_id(self._n, self.tag)

    def ended(self, result: NavResultSample) -> None:
        """Keep ``result`` for queries (the oldest goes past ``keep``)."""
        with self._lock:
            self._results[result.goal_id] = result
            while len(self._results) > self._keep:
                self._results.popitem(last=False)
        self.outcomes[result.outcome] = self.outcomes.get(result.outcome, 0) + 1

    def result(self, goal_id: str) -> NavResultSample | None:
        """The result of ``goal_id``, if it ended and is still kept."""
        with self._lock:
            return self._results.get(goal_id)

    def known(self, goal_id: str) -> bool:
        """Whether ``goal_id`` was handed out by this service."""
        tag, _, n = goal_id.rpartition("-")
        return tag == self.tag and n.isdigit() and 0 < int(n) <= self._n
