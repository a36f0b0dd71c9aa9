"""Validated run-time configuration: one pydantic model per section of ``config/default.toml``.

Every tunable of the runtime lives here with its default; ``load_config`` reads a TOML file and
turns validation failures into a ``ConfigError`` naming the file and the dotted key path.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from fusion_runtime.fusion.settings import (
    CONTROLLER_NAMES,
    AvoidConfig,
    ControllersConfig,
    CorridorConfig,
    DifConfig,
    FusionConfig,
    FuzzyConfig,
    GoalConfig,
    InverseDynamicsConfig,
    PerceptionConfig,
    Section,
    SupervisorConfig,
    WallConfig,
)

__all__ = [
    "CONTROLLER_NAMES",
    "Config",
    "ConfigError",
    "load_config",
    "config_to_dict",
    "with_overrides",
    "RobotConfig",
    "LinkConfig",
    "LoopConfig",
    "TeleopConfig",
    "LocalizationConfig",
    "ServiceConfig",
    "TelemetryConfig",
    "FusionConfig",
    "InverseDynamicsConfig",
    "PerceptionConfig",
    "FuzzyConfig",
    "CorridorConfig",
    "GoalConfig",
    "AvoidConfig",
    "WallConfig",
    "ControllersConfig",
    "DifConfig",
    "SupervisorConfig",
    "MetricsConfig",
    "RouteConfig",
]

class ConfigError(Exception):
    """A configuration file could not be read or did not validate; str names file and key."""


class RobotConfig(Section):
    """Which robot: name (used in telemetry keys), SYNC2 subtype override, parameter overrides."""

    name: str = Field("p2dx", pattern=r"^[a-z0-9_-]+$")
    subtype: str | None = None
    params: dict[str, float] = Field(default_factory=dict)


class LinkConfig(Section):
    """Serial link and ARCOS connection (seconds)."""

    baud: int = Field(9600, gt=0)
    sync_timeout_s: float = Field(1.0, gt=0)
    sync_retries: int = Field(5, ge=1)
    config_window_s: float = Field(1.0, gt=0)
    sip_timeout_s: float = Field(2.0, gt=0)
    pulse_interval_s: float = Field(0.5, gt=0)
    enable_motors: bool = True
    sonar: bool = True
    # Sent after OPEN when set (SETA/SETRA, ARCOS.md §3); unset = the robot's FLASH values.
    trans_accel_mm_s2: float | None = Field(500.0, gt=0)
    trans_decel_mm_s2: float | None = Field(500.0, gt=0)
    rot_accel_deg_s2: float | None = Field(None, gt=0)
    rot_decel_deg_s2: float | None = Field(None, gt=0)
    trans_vel_max_mm_s: float | None = Field(None, gt=0)  # SETV after OPEN
    rot_vel_max_deg_s: float | None = Field(None, gt=0)  # SETRV after OPEN
    # A connect try that gets no SIP within open_timeout_s of OPEN is retried (backoff
    # 0.1 s doubling to 1 s) until connect_timeout_s; a command the robot did not take
    # (CONFIG values, SIP flags) is sent again up to verify_retries times.
    connect_timeout_s: float = Field(8.0, gt=0)
    open_timeout_s: float = Field(1.0, gt=0)
    verify_retries: int = Field(3, ge=0)
    # Mission time: "auto" runs on the robot's uC TIME when its SIPs carry it (this project's
    # emulator, newer ARCOS firmware) and on the wall clock otherwise (docs/clock.md).
    clock: Literal["auto", "wall", "robot"] = "auto"


class LoopConfig(Section):
    """Real-time loop and its watchdogs (mm, mm/s, seconds)."""

    goal_tolerance_mm: float = Field(100.0, gt=0)
    stale_after_s: float = Field(0.35, gt=0)  # no SIP for this long (wall s): hold still
    # While a SIP went missing among the last 20, each cycle's VEL and RVEL go out this many
    # times in one write: a command lost on the way leaves the robot on the one before, for
    # another cycle or more (docs/reliability.md, "Commands twice on a lossy link"). 1: once.
    command_copies_on_loss: int = Field(2, ge=1, le=4)
    # A sonar reading at most this old on the robot clock is used as read. The 16-disc ring
    # refreshes a disc about every 0.3 s: 1 s rides out a few lost SIPs (docs/clock.md).
    sonar_max_age_s: float = Field(1.0, gt=0)
    # An older reading, up to this age, is carried to the current pose by odometry
    # (RobotState.held_ranges): 2 s rides out the bursts of lost SIPs of a link that loses
    # half of them (docs/reliability.md, "The fault suite").
    sonar_hold_s: float = Field(2.0, gt=0)
    hold_on_stale: bool = True
    cycle_deadline_s: float = Field(0.1, gt=0)
    # Mission time limit; unset = max(timeout_min_s, timeout_factor x straight-line distance
    # to the goal / controllers.v_max_mm_s).
    max_duration_s: float | None = Field(None, gt=0)
    timeout_factor: float = Field(4.0, gt=0)
    timeout_min_s: float = Field(120.0, gt=0)
    on_link_loss: Literal["stop", "resume"] = "stop"
    reconnect_backoff_min_s: float = Field(0.5, gt=0)
    reconnect_backoff_max_s: float = Field(5.0, gt=0)
    # Motors off while the mission wants motion: ENABLE re-sent motors_enable_retries times,
    # motors_enable_interval_s apart; then "stop" (outcome motors_disabled) or "wait".
    on_motors_off: Literal["stop", "wait"] = "stop"
    motors_enable_retries: int = Field(3, ge=0)
    motors_enable_interval_s: float = Field(0.5, gt=0)
    # Wheels stalled for stall_time_s while commanding forward (>= stall_min_vel_mm_s):
    # "stop" (outcome stalled) or "backoff" (reverse backoff_distance_mm at backoff_speed_mm_s,
    # at most backoff_max times per mission, then stalled).
    on_stall: Literal["stop", "backoff"] = "stop"
    stall_time_s: float = Field(1.0, gt=0)
    stall_min_vel_mm_s: float = Field(20.0, ge=0)
    backoff_distance_mm: float = Field(300.0, gt=0, le=2000)
    backoff_speed_mm_s: float = Field(150.0, gt=0, le=500)
    backoff_max: int = Field(3, ge=1)
    # No progress: the distance to the goal did not fall by progress_min_mm within
    # progress_window_s (time spent waiting for motors or backing off does not count).
    progress_window_s: float = Field(30.0, gt=0)
    progress_min_mm: float = Field(500.0, gt=0)
    # Before no_progress ends the mission, this many recoveries: a turn on the spot to the
    # open heading nearest the goal, in a sense the body can sweep clear of the sonar echoes,
    # then the fusion starts afresh and the window again (fusion_runtime/recovery.py); none
    # after stall bits in the window. 0: end at once.
    progress_recoveries: int = Field(1, ge=0, le=5)
    # A recovery with no turn clear and no straight lane behind backs out along the last
    # retrace_mm of the path the robot drove forward (fusion_runtime/retrace.py); 0: never.
    retrace_mm: float = Field(1000.0, ge=0, le=3000)
    # The same when the robot stayed within 350 mm of one spot for retrace_after_s (robot s)
    # of cycles meant to move it; 0: only at a no-progress window.
    retrace_after_s: float = Field(10.0, ge=0)
    # Without a map, a no-progress window is first answered with a route to the goal on the
    # sonar grid (unseen cells free), up to this many times a mission, before any recovery
    # turn (fusion_runtime/mapping); 0: never. On a map, and without one on a route the grid
    # gave, every replan_check_s of robot time (after the command) the route is checked
    # against the grid and planned again when the sonar has found something on it that the
    # map lacks (without a map: cells above log odds 1.5). When the grid leaves no route for
    # the body at all, the mission ends unreachable, the robot stopped: at once after a
    # no-progress window, else once the robot is within unreachable_sight_mm of where its
    # route is blocked.
    replans: int = Field(2, ge=0, le=10)
    # Without a map the grid is asked for such a route sooner, once replan_after_s (robot s)
    # have passed without progress, as Nav2's progress checker (0.5 m in 10 s) hands over to
    # its planner, and again every replan_after_s while no progress comes. That route is
    # taken only when it turns the robot back (more than 90 deg from the goal's bearing: a
    # dead end); it is not counted among the replans and the window runs on, its recovery
    # turn left for later. 0: only at a window.
    replan_after_s: float = Field(10.0, ge=0)
    replan_check_s: float = Field(1.0, ge=0)  # 0: routes are never checked
    unreachable_sight_mm: float = Field(1500.0, gt=0)
    # After a reconnect without a localizer: the echoes of reanchor_s (robot s) are matched
    # to the sonar grid, and the pose moved by at most reanchor_reach_mm / _deg each way
    # (0 s: go on from the last known pose, as before; docs/mapping.md)
    # A controller that closed its session (not one found still open, which drove on until
    # its watchdog) is taken to have kept its speeds this long after the last SIP the host
    # got, and then to have slowed down (fusion_runtime/blackout.py; docs/mapping.md)
    stop_lag_s: float = Field(0.2, ge=0)
    reanchor_s: float = Field(0.0, ge=0)
    reanchor_reach_mm: float = Field(600.0, gt=0)
    reanchor_reach_deg: float = Field(25.0, gt=0, le=90)
    # A tight fused turn (arc radius under 400 mm) that would sweep the body nearer than
    # 50 mm to a sonar echo of the last 3 s, over its next half second (plus the longest of
    # the last SIP gaps beyond the cycle, recovery.guard_horizon_s) and its stop, turns
    # the other way when that is clear, else goes on straight while the lane ahead is open,
    # else backs straight away while the lane behind is open, else stops; a map route's turn
    # on the spot that would not sweep clear goes the long way round or lets the fusion
    # drive; in a standoff the margin is 10 mm for 2 s (fusion_runtime/recovery.py).
    # false: as fused and as routed.
    turn_guard: bool = True
    # A forward fused command on a wider arc, or straight, whose next half second (longer
    # on a lossy link, as for the turn guard) and stop would bring the body nearer than
    # 50 mm to a sonar echo (or nearer than it is): the nearest rotation rate within
    # 30 deg/s that keeps it, then the same at half the speed, else as fused
    # (fusion_runtime/side_guard.py). Only with turn_guard on.
    side_guard: bool = True

    @model_validator(mode="after")
    def _backoff_order(self) -> LoopConfig:
        if self.reconnect_backoff_max_s < self.reconnect_backoff_min_s:
            raise ValueError("reconnect_backoff_max_s must be >= reconnect_backoff_min_s")
        return self


class TelemetryConfig(Section):
    """Zenoh telemetry; defaults stay on loopback."""

    enabled: bool = True
    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    zenoh_config: str | None = None
    accept_commands: bool = False
    queue_size: int = Field(256, ge=1)
    max_payload_bytes: int = Field(4096, ge=64)
    health_period_s: float = Field(1.0, gt=0)
    grid_period_s: float = Field(1.0, ge=0)  # s between sonar grid samples; 0: none


class MetricsConfig(Section):
    """Ideal values of the paper's Table 3 and the smoothness sampling period."""

    v_max_mm_s: float = Field(300.0, gt=0)
    smoothness_period_s: float = Field(0.2, gt=0)


class RouteConfig(Section):
    """Map missions (``p2dx run --map``): the global route and its waypoints (mm).

    The route keeps robot_radius_mm + margin_mm from the map's lines, points and boxes;
    robot_radius_mm is the body's reach sideways while it drives along the route (half the
    Pioneer's 425 mm width). Below that clearance + comfort_mm the planner prefers the middle.
    A waypoint is reached within waypoint_reach_mm, or passed within 3 x that. A waypoint more
    than turn_in_place_deg off the heading is faced first by turning on the spot (at up to
    turn_w_deg_s, until within 20 degrees). The expected
    odometry error of a mission is odometry_error_ratio x the route length. Each fused command
    of a map mission is checked against the map: its path until the robot could stop must keep
    the body envelope_margin_mm from every solid (or no nearer than it is), else the nearest
    command that does goes out (docs/missions.md; 0 = off). Where the route itself leaves the
    body less than that, the envelope keeps what the route keeps. The body is the rectangle
    body_front_mm ahead of the axle, body_rear_mm behind it and robot_radius_mm to each side;
    a waypoint where it would come within 150 mm on the route is moved up to body_fit_mm to
    where it keeps more (0 = off).
    """

    robot_radius_mm: float = Field(215.0, gt=0)
    margin_mm: float = Field(100.0, ge=0)
    comfort_mm: float = Field(300.0, ge=0)
    resolution_mm: float = Field(50.0, ge=10, le=500)
    waypoint_reach_mm: float = Field(300.0, gt=0)
    turn_in_place_deg: float = Field(100.0, ge=20, le=180)
    turn_w_deg_s: float = Field(45.0, gt=0)
    odometry_error_ratio: float = Field(0.02, ge=0, le=1)
    envelope_margin_mm: float = Field(150.0, ge=0)
    body_front_mm: float = Field(210.0, gt=0)
    body_rear_mm: float = Field(301.0, gt=0)
    body_fit_mm: float = Field(200.0, ge=0)


class LocalizationConfig(Section):
    """Sonar Monte Carlo localization on the map (``--localization mcl``; docs/localization.md).
    Its random draws come from ``seed``.

    Particles: ``particles`` at the start; with kld on, each resampling keeps as many as
    Fox's KLD bound asks (kld_err, kld_z over bins of kld_bin_mm and kld_bin_deg) within
    min_particles..max_particles. The start spread is start_std_mm and start_std_deg (1 sigma);
    global localization spreads global_particles over the map's free space. An update runs
    after update_min_mm of travel or update_min_deg of turn, with the readings of the last
    readings_kept firings. Motion noise (amcl's odom_alpha1..4): alpha_rot_rot rad of turn
    per rad turned, alpha_rot_trans rad per mm, alpha_trans_trans mm per mm, alpha_trans_rot
    mm per rad. The sensor model is the likelihood field (or the beam model with
    model = "beam"): the distance from a reading's echo to the nearest line on a grid of
    field_resolution_mm, scored sigma_hit_mm, with z_hit / z_rand mixing a hit with a random
    reading; readings of no echo are left out. The log likelihood of a particle is the sum
    over readings times beam_weight (readings are not independent), or a smaller exponent if
    that would leave an effective sample below min_ess_ratio of the particles (tempering: a
    wide spread is not collapsed onto one hypothesis by one scan). Recovery adds random
    particles when the short-term likelihood per echo falls below recovery_ratio times the
    long-term one (amcl's recovery_alpha_slow and _fast; once started, until it is back to
    the long-term one) or below recovery_quality, up to
    recovery_max_share of
    the set: the best fits to the readings among recovery_candidates poses drawn, a share
    recovery_near of them within recovery_radius_mm of the estimate, the rest over the whole
    free space.
    """

    particles: int = Field(500, ge=10, le=100_000)
    seed: int = 0
    kld: bool = True
    min_particles: int = Field(200, ge=10)
    max_particles: int = Field(5000, ge=10, le=100_000)
    kld_err: float = Field(0.01, gt=0, lt=1)
    kld_z: float = Field(2.33, gt=0)
    kld_bin_mm: float = Field(500.0, gt=0)
    kld_bin_deg: float = Field(10.0, gt=0)
    start_std_mm: float = Field(100.0, ge=0)
    start_std_deg: float = Field(5.0, ge=0)
    global_particles: int = Field(20_000, ge=100, le=200_000)
    update_min_mm: float = Field(200.0, ge=0)
    update_min_deg: float = Field(20.0, ge=0)
    readings_kept: int = Field(32, ge=1, le=512)
    alpha_rot_rot: float = Field(0.05, ge=0)
    alpha_rot_trans: float = Field(0.0001, ge=0)
    alpha_trans_trans: float = Field(0.05, ge=0)
    alpha_trans_rot: float = Field(20.0, ge=0)
    model: Literal["field", "beam"] = "field"
    field_resolution_mm: float = Field(50.0, ge=10, le=500)
    sigma_hit_mm: float = Field(100.0, gt=0)
    z_hit: float = Field(0.85, ge=0, le=1)
    z_rand: float = Field(0.15, ge=0, le=1)
    z_short: float = Field(0.05, ge=0, le=1)
    z_max: float = Field(0.05, ge=0, le=1)
    lambda_short_per_mm: float = Field(0.001, gt=0)
    beam_weight: float = Field(0.5, gt=0, le=1)
    min_ess_ratio: float = Field(0.1, ge=0, le=1)
    recovery_alpha_slow: float = Field(0.01, ge=0, le=1)
    recovery_alpha_fast: float = Field(0.1, ge=0, le=1)
    recovery_ratio: float = Field(0.9, gt=0, le=1)
    recovery_quality: float = Field(0.6, ge=0, le=1)
    recovery_max_share: float = Field(0.25, ge=0, le=1)
    recovery_candidates: int = Field(5000, ge=1, le=100_000)
    recovery_near: float = Field(0.5, ge=0, le=1)
    recovery_radius_mm: float = Field(3000.0, gt=0)

    @model_validator(mode="after")
    def _bounds_in_order(self) -> LocalizationConfig:
        if self.min_particles > self.max_particles:
            raise ValueError(f"min_particles ({self.min_particles}) is above max_particles "
                             f"({self.max_particles})")
        return self


class TeleopConfig(Section):
    """Driving by hand (``p2dx serve``'s ``cmd_vel``): the deadman and the sonar limiter.

    The robot stops when no command arrived for timeout_s (host seconds: the deadman watches
    the client, whose commands come on the host's clock). Commands are clamped to v_max_mm_s
    and w_max_deg_s. With limiter on, the forward (backward) speed is capped so the robot can
    stop, at the controller's deceleration, stop_margin_mm short of the nearest echo in a lane
    as wide as its body plus side_margin_mm a side; ranges are shortened by the distance
    driven in reading_age_s (how old a held reading can be) and in one SIP cycle.
    """

    timeout_s: float = Field(0.5, gt=0, le=60)
    v_max_mm_s: float = Field(750.0, gt=0, le=2000)
    w_max_deg_s: float = Field(100.0, gt=0, le=360)
    limiter: bool = True
    stop_margin_mm: float = Field(150.0, ge=0)
    side_margin_mm: float = Field(50.0, ge=0)
    reading_age_s: float = Field(0.3, ge=0, le=5)


class ServiceConfig(Section):
    """``p2dx serve``: reconnecting, motors, goals and their results.

    Connect tries are spaced reconnect_min_s, doubling up to reconnect_max_s (host s). A motors
    request sends ENABLE up to motors_tries times, motors_sips_per_try SIPs apart, and then
    answers with the reason. The last results_kept goal results answer ``nav/result`` queries.
    When the link goes, the robot is taken to brake from its last speeds at lost_decel_mm_s2 and
    lost_rot_decel_deg_s2: a controller that closes or resets goes back to its own default
    limits (ARCOS's CONFIG defaults and AMRISim's: 300 mm/s², 100 °/s²), not to the ones the
    service set; the frame moves by that braking.
    """

    reconnect_min_s: float = Field(0.5, gt=0)
    reconnect_max_s: float = Field(30.0, gt=0, le=30)
    motors_tries: int = Field(3, ge=1, le=20)
    motors_sips_per_try: int = Field(5, ge=1, le=100)
    results_kept: int = Field(1000, ge=1)
    reply_timeout_s: float = Field(5.0, gt=0, le=60)
    lost_decel_mm_s2: float = Field(300.0, gt=0)
    lost_rot_decel_deg_s2: float = Field(100.0, gt=0)

    @model_validator(mode="after")
    def _backoff_order(self) -> ServiceConfig:
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError("reconnect_max_s must be >= reconnect_min_s")
        return self


class Config(Section):
    """The whole configuration; every section has defaults."""

    robot: RobotConfig = RobotConfig()
    link: LinkConfig = LinkConfig()
    loop: LoopConfig = LoopConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    fusion: FusionConfig = FusionConfig()
    inverse_dynamics: InverseDynamicsConfig = InverseDynamicsConfig()
    perception: PerceptionConfig = PerceptionConfig()
    fuzzy: FuzzyConfig = FuzzyConfig()
    controllers: ControllersConfig = ControllersConfig()
    dif: DifConfig = DifConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    metrics: MetricsConfig = MetricsConfig()
    route: RouteConfig = RouteConfig()
    teleop: TeleopConfig = TeleopConfig()
    service: ServiceConfig = ServiceConfig()
    localization: LocalizationConfig = LocalizationConfig()

    @model_validator(mode="after")
    def _protected_are_controllers(self) -> Config:
        known = set(self.fusion.controller_names) | set(CONTROLLER_NAMES)
        bad = [n for n in self.supervisor.never_eliminate if n not in known]
        if bad:
            raise ValueError(f"supervisor.never_eliminate: unknown controller names {bad} "
                             f"(fusion.controllers: {list(self.fusion.controller_names)})")
        return self


def _key(loc: tuple[int | str, ...]) -> str:
    """A dotted key path with list positions as ``[k]``: ``fusion.controllers[4]``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _format_errors(where: str, exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        key = _key(err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        lines.append(f"{where}: {key}: {msg}" if key else f"{where}: {msg}")
    return "\n".join(lines)


def load_config(path: str | Path | None) -> Config:
    """Read and validate a TOML configuration file; ``None`` gives the defaults.

    Raises ConfigError (message ``"<file>: <dotted.key>: <problem>"``, one line per problem)
    when the file cannot be read, is not TOML, or does not validate.
    """
    if path is None:
        return Config()
    where = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from exc
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(where, exc)) from exc


def with_overrides(cfg: Config, **sections: dict[str, Any]) -> Config:
    """A copy of ``cfg`` with keys of sections replaced, e.g. ``loop={"on_stall": "backoff"}``;
    ``None`` values are skipped (an option not given). Raises ConfigError for a bad value."""
    update: dict[str, Any] = {}
    for name, changes in sections.items():
        given = {k: v for k, v in changes.items() if v is not None}
        if not given:
            continue
        section = getattr(cfg, name)
        try:
            update[name] = type(section).model_validate({**section.model_dump(), **given})
        except ValidationError as exc:
            lines = [f"{_key((name, *e['loc']))}: {e['msg']}" for e in exc.errors()]
            raise ConfigError("\n".join(lines)) from exc
    return cfg.model_copy(update=update) if update else cfg


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """Plain JSON-compatible dict of the configuration (tuples become lists, None stays None)."""
    return cfg.model_dump(mode="json")
