"""What the robot publishes: versioned payload models of state, fusion, command and health.

JSON has no ``inf``/``nan``: wherever a record holds a non-finite float the payload holds
``null`` (sonar: no echo or no fresh reading; covariance: ∞ = eliminated; distances: nothing
in range). Units: mm, mm/s, deg/s, rad, V, s.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "Payload", "StatePayload", "ControllerPayload", "FusionPayload", "CommandPayload",
    "HealthPayload", "GridPayload", "MODES", "BATTERY_LEVELS",
]

#: what the robot is doing: nothing, driven by hand, or navigating to a goal
MODES = ("idle", "teleop", "navigate")
#: battery levels, with p2os's thresholds (warning below 11.75 V, error below 11.0 V)
BATTERY_LEVELS = ("ok", "warning", "error", "unknown")

Mode = Literal["idle", "teleop", "navigate"]
BatteryLevel = Literal["ok", "warning", "error", "unknown"]


class Payload(BaseModel):
    """Base of every published payload: unknown fields are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, serialize_by_alias=True)


class StatePayload(Payload):
    """``p2dx/<robot>/state``: one SIP. Pose mm/rad, speeds mm/s and deg/s, battery V.

    ``mode`` is the service's mode (``p2dx run`` is always ``navigate``); ``frame`` names the
    frame of the pose: ``odometry`` (the odometry at the first connect) or ``map``.
    ``pose_source`` says where the pose comes from: ``odometry`` (dead reckoning) or ``mcl``
    (sonar Monte Carlo localization on the map), and with ``mcl`` ``pose_cov`` holds its
    covariance (xx, xy, yy in mm^2, heading in rad^2) and ``odom_x_mm``, ``odom_y_mm`` where
    dead reckoning alone would put the robot.
    """

    schema_: Literal["p2dx.state/2"] = Field(default="p2dx.state/2", alias="schema")
    robot: str
    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    v_mm_s: float
    w_deg_s: float
    left_mm_s: float
    right_mm_s: float
    battery_v: float
    stall_left: bool
    stall_right: bool
    motors_enabled: bool
    sonar_mm: list[float | None]
    mode: Mode = "navigate"
    frame: Literal["odometry", "map"] = "odometry"
    pose_source: Literal["odometry", "mcl"] = "odometry"
    pose_cov: list[float | None] | None = None
    odom_x_mm: float | None = None
    odom_y_mm: float | None = None


class ControllerPayload(Payload):
    """One controller inside a fusion payload; covariance null = ∞ (eliminated)."""

    name: str
    v_mm_s: float | None
    w_deg_s: float | None
    energy: float | None
    in_context: bool
    covariance_v: float | None
    covariance_w: float | None
    active: bool


class FusionPayload(Payload):
    """``p2dx/<robot>/fusion``: one control cycle (percept, R1..R4, controllers, fused output)."""

    schema_: Literal["p2dx.fusion/1"] = Field(default="p2dx.fusion/1", alias="schema")
    robot: str
    cycle: int
    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    goal_x_mm: float
    goal_y_mm: float
    d_min_mm: float | None
    d_left_mm: float | None
    d_right_mm: float | None
    fuzzy_r: list[float | None] = Field(min_length=4, max_length=4)
    controllers: list[ControllerPayload]
    active: list[str]
    fused_v_mm_s: float | None
    fused_w_deg_s: float | None
    total_energy: float | None
    phase: int
    phase_changed: bool
    eliminated: list[str]
    compute_s: float
    late: bool
    notes: list[str]
    waypoint: int = -1  # active waypoint of the route (0-based); -1 = no route


class CommandPayload(Payload):
    """``p2dx/<robot>/command``: the VEL (mm/s) and RVEL (deg/s) actually sent."""

    schema_: Literal["p2dx.command/1"] = Field(default="p2dx.command/1", alias="schema")
    robot: str
    t: float
    cycle: int
    vel_mm_s: int
    rvel_deg_s: int


class HealthPayload(Payload):
    """``p2dx/<robot>/health``: link and loop health (rates Hz, latencies µs, counters).

    The fields after ``turn_guards`` come from ``p2dx serve``: its mode, the battery (V and
    level), the connect tries since the link went (``link_tries``, ``next_try_s`` s until the
    next), reconnects so far, and ``unobserved_mm``: how far the robot may have moved while
    nobody watched it (0 while the link is up and nothing was missed). ``ros_dropped``: the
    records the ROS 2 node (``serve --ros2``) dropped because its queue was full.
    """

    schema_: Literal["p2dx.health/1"] = Field(default="p2dx.health/1", alias="schema")
    robot: str
    t: float
    link: str
    sip_rate_hz: float | None
    checksum_errors: int
    resyncs: int
    skipped_bytes: int
    cycle_p50_us: float | None
    cycle_p99_us: float | None
    late_cycles: int
    cycles: int
    telemetry_dropped: int
    rejected_inputs: int
    motors: str = "on"
    motors_wait_s: float = 0.0
    stalls: int = 0
    backoffs: int = 0
    recoveries: int = 0
    turn_guards: int = 0
    mode: Mode = "navigate"
    battery_v: float | None = None
    battery: BatteryLevel = "unknown"
    link_tries: int = 0
    next_try_s: float | None = None
    reconnects: int = 0
    unobserved_mm: float = 0.0
    last_error: str = ""
    ros_dropped: int = 0


class GridPayload(Payload):
    """``p2dx/<robot>/grid``: the mission's sonar occupancy grid, about once a second
    (``telemetry.grid_period_s``) and once more when the mission ends.

    ``cells``: base64 of ``width`` × ``height`` signed bytes, row-major with x fastest, row 0
    along the grid's lower edge; each cell ``resolution_mm`` square, the corner of cell (0, 0)
    at (``origin_x_mm``, ``origin_y_mm``) in ``frame``. A byte is -1 where nothing is known,
    else the percent probability that the cell is occupied (0–100): the values of
    nav_msgs/OccupancyGrid. With a map the grid covers it and starts from its lines; without
    one it is the box the sonar has seen. ``found``: cells the sonar found occupied that the
    map does not have.
    """

    schema_: Literal["p2dx.grid/1"] = Field(default="p2dx.grid/1", alias="schema")
    robot: str
    t: float
    frame: Literal["odometry", "map"] = "odometry"
    resolution_mm: float
    origin_x_mm: float
    origin_y_mm: float
    width: int
    height: int
    cells: str
    found: int = 0
