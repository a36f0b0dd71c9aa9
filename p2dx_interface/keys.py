"""Key expressions of the robot interface: ``p2dx/<robot>/<suffix>``, robot names, and the
suffix of every key the service publishes, serves or takes."""

from __future__ import annotations

import re

from p2dx_interface.errors import TelemetryConfigError

__all__ = [
    "ROOT", "validate_robot_name", "key_for", "key_suffix", "robot_of",
    "STATE", "FUSION", "COMMAND", "HEALTH", "GRID", "ALIVE", "CONFIG", "METRICS", "GOAL", "STOP",
    "CMD_VEL", "NAV_GOAL", "NAV_FEEDBACK", "NAV_RESULT", "NAV_CANCEL", "MOTORS", "STATUS",
    "INITIAL_POSE",
]

ROOT = "p2dx"

STATE = "state"  # publication, every SIP
FUSION = "fusion"  # publication, every control cycle
COMMAND = "command"  # publication, every command sent
HEALTH = "health"  # publication, about once a second
GRID = "grid"  # publication, about once a second: the sonar occupancy grid
ALIVE = "alive"  # liveliness token while the robot is connected
CONFIG = "config"  # queryable: the active configuration
METRICS = "metrics"  # queryable: Table 3 so far
GOAL = "goal"  # input of `p2dx run --accept-commands`: a new goal
STOP = "stop"  # input of `p2dx run --accept-commands`: end the mission
CMD_VEL = "cmd_vel"  # input of `p2dx serve`, streamed: teleop speeds
NAV_GOAL = "nav/goal"  # queryable of `p2dx serve`: start a navigation goal
NAV_FEEDBACK = "nav/feedback"  # publication, every cycle of a goal
NAV_RESULT = "nav/result"  # publication once per goal, and queryable by goal id
NAV_CANCEL = "nav/cancel"  # queryable: cancel the active goal
MOTORS = "motors"  # queryable: motors on/off, answered once the SIPs show it
STATUS = "status"  # queryable: connection, mode, pose, battery, goal, counters
INITIAL_POSE = "initial_pose"  # queryable: where the robot is, to start localization from

_ROBOT_RE = re.compile(r"[A-Za-z0-9_-]+")


def validate_robot_name(name: str) -> str:
    """Return ``name`` if it is a valid key segment ([A-Za-z0-9_-]+), else raise
    TelemetryConfigError naming it."""
    if not isinstance(name, str) or _ROBOT_RE.fullmatch(name) is None:
        raise TelemetryConfigError(
            f"telemetry robot name {name!r} is invalid: use letters, digits, '_' or '-'"
        )
    return name


def key_for(robot: str, suffix: str) -> str:
    """Key expression ``p2dx/<robot>/<suffix>``."""
    return f"{ROOT}/{robot}/{suffix}"


def key_suffix(key: str) -> str:
    """What follows ``p2dx/<robot>/`` (``p2dx/r1/state`` -> ``state``,
    ``p2dx/r1/nav/result`` -> ``nav/result``); the last segment of any other key."""
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == ROOT:
        return parts[2]
    return key.rsplit("/", 1)[-1]


def robot_of(key: str) -> str | None:
    """The robot segment of ``p2dx/<robot>/...``, or None for another key."""
    parts = key.split("/", 2)
    return parts[1] if len(parts) >= 2 and parts[0] == ROOT and parts[1] else None
