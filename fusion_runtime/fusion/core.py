"""One full control cycle of the paper's architecture: ``FusionCore.step`` -> ``CycleRecord``.

perceive -> fuzzy R1..R4 -> four controllers -> supervisor (eliminated: R = inf) -> fuser ->
clip to v_max / w_max -> optional inverse-dynamics compensation of the w channel (eq. 3-5).

The Python blocks are the definition. The cycle runs in C (``_cycle.c``) only for what the C
implements (the four built-in controllers in their order, a built-in fusion method), when the
extension is built and on the Python whose ``math.hypot`` it reproduces (3.11): the same float
operations, so a record is the same bits either way (docs/fusion.md). ``P2DX_PURE_PYTHON=1``
(or ``P2DX_PYTHON_CORE=1``) keeps it in Python; ``FusionCore.engine`` says which one runs, and
``engine_reason`` why.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from fusion_runtime.fusion.controllers import (
    AvoidController,
    Controller,
    CorridorController,
    GoalController,
    Pose,
    WallController,
)
from fusion_runtime.fusion.controllers.base import REVERSE_MARGIN_RAD, clip
from fusion_runtime.fusion.fusion_methods import make_fuser
from fusion_runtime.fusion.fuzzy import FuzzyCovariances
from fusion_runtime.fusion.perception import SonarGeometry, perceive, perception_constants
from fusion_runtime.fusion.plugin_spec import CONTROLLER_GROUP, PluginError, load_spec
from fusion_runtime.fusion.settings import (
    CONTROLLER_NAMES,
    METHOD_NAMES,
    ControllersConfig,
    CoreSettings,
    InverseDynamicsConfig,
    priority_order,
)
from fusion_runtime.fusion.supervisor import Supervisor
from fusion_runtime.records import ControllerOutput, CycleRecord
from p2dx_records.accel import Accel, built, load

__all__ = ["InverseDynamics", "FusionCore", "C_CORE", "CYCLE", "BUILTIN_CONTROLLERS",
           "fusion_engine", "engine_line", "build_controllers"]

_INF = math.inf
_CYCLE_MODULE = "fusion_runtime.fusion._cycle"
# math.hypot pairs on which the C cycle's reproduction of CPython 3.11's hypot is checked at
# import: the last bit differs from the C library's hypot on some of them
_HYPOT_CHECK = ((3.0, 4.0), (0.1, 0.2), (1e-300, 3e-301), (123.456, -7.25e3), (5e-324, 1e-310),
                (1.0000000000000002, 1e-8), (-2.5e8, 3.75e7))


def _check_hypot(acc: Accel) -> Accel:
    if acc.module is None:
        return acc
    c_hypot = acc.module.hypot
    for a, b in _HYPOT_CHECK:
        if struct.pack("<d", c_hypot(a, b)) != struct.pack("<d", math.hypot(a, b)):
            return Accel(acc.name, None, f"its hypot({a!r}, {b!r}) is not math.hypot's bits")
    return acc


#: the cycle in C (fusion_runtime/fusion/_cycle.c), built by the install if it can, or None with
#: the reason: not built, P2DX_PURE_PYTHON=1 or P2DX_PYTHON_CORE=1, or another Python than 3.11
#: (the C reproduces CPython 3.11's math.hypot; checked on a few pairs too)
CYCLE: Accel = _check_hypot(load(_CYCLE_MODULE, alias="P2DX_PYTHON_CORE", python=(3, 11)))
#: the C cycle runs for the configurations it implements
C_CORE: bool = CYCLE.module is not None
_METHODS = METHOD_NAMES  # the C engine's method numbers, in this order

#: the controllers the configuration names without a module (R1..R4)
BUILTIN_CONTROLLERS: dict[str, type[Any]] = {
    "corridor": CorridorController, "goal": GoalController, "avoid": AvoidController,
    "wall": WallController,
}


def build_controllers(specs: Sequence[str], cfg: ControllersConfig) -> tuple[Controller, ...]:
    """One controller per spec of ``fusion.controllers`` (a built-in name, ``module:Class`` or
    an entry point), each called with the controllers section. Raises PluginError (a
    ValueError) naming the spec that names no controller."""
    out: list[Controller] = []
    for k, spec in enumerate(specs):
        try:
            cls = BUILTIN_CONTROLLERS.get(spec) or load_spec(spec, CONTROLLER_GROUP,
                                                             CONTROLLER_NAMES)
            if not callable(cls):
                raise PluginError(f"{spec!r} is not a controller class")
            controller: Controller = cls(cfg)
        except PluginError as exc:
            raise PluginError(f"fusion.controllers[{k}]: {exc}") from exc
        out.append(controller)
    return tuple(out)


def fusion_engine(cfg: CoreSettings, use_c: bool | None = None) -> tuple[str, str]:
    """Which cycle a ``FusionCore`` of ``cfg`` runs, and why: ``("c", why)`` or
    ``("python", why)``; the reason names the first thing that keeps the C out.

    ``use_c`` False asks for the Python; True asks for the C whatever ``P2DX_PURE_PYTHON`` and
    the version say (RuntimeError, with the reason, when the C cannot run ``cfg``).
    """
    specs = tuple(cfg.fusion.controllers)
    reason = ""
    if specs != CONTROLLER_NAMES:
        foreign = [s for s in specs if s not in CONTROLLER_NAMES]
        reason = (f"controller {foreign[0]!r} is not in the C cycle" if foreign else
                  f"controllers {list(specs)} are not the C cycle's "
                  f"{', '.join(CONTROLLER_NAMES)} in that order")
    elif cfg.fusion.method not in _METHODS:
        reason = f"fusion method {cfg.fusion.method!r} is not in the C cycle"
    if use_c is False:
        return "python", "use_c=False"
    if use_c:
        if reason:
            raise RuntimeError(f"the C fusion cycle cannot run this configuration: {reason}")
        if built(_CYCLE_MODULE) is None:
            raise RuntimeError(f"the C fusion cycle ({_CYCLE_MODULE}) is not built")
        return "c", "use_c=True"
    if reason:
        return "python", reason
    if CYCLE.module is None:
        return "python", f"the C cycle is {CYCLE.reason}"
    return "c", "built-in controllers and fusion method"


class InverseDynamics:
    """Inverse-dynamics law of eq. (3)-(5) for the model w/w_r = k/(s^2 + a s + b) (eq. 1).

    w_r = (1/k) * (eta + a*dw/dt + b*w),   eta = d2w_d/dt2 + kd*d(w_d - w)/dt + kp*(w_d - w)
    with w_d the fused (desired) angular velocity and w the measured one (deg/s). Derivatives
    are backward differences over the cycle period (zero on the first call and when dt <= 0).
    With exact model knowledge the error obeys e'' + kd e' + kp e = 0 (eq. 7).
    """

    __slots__ = ("_cfg", "_t", "_wd", "_wd_dot", "_w")

    def __init__(self, cfg: InverseDynamicsConfig) -> None:
        self._cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget the derivative history."""
        self._t: float | None = None
        self._wd = 0.0
        self._wd_dot = 0.0
        self._w = 0.0

    def command(self, t: float, w_d: float, w: float) -> float:
        """Reference w_r (deg/s) at time ``t`` (s) for desired ``w_d`` and measured ``w``."""
        c = self._cfg
        dt = -1.0 if self._t is None else t - self._t
        if dt > 0.0:
            wd_dot = (w_d - self._wd) / dt
            wd_ddot = (wd_dot - self._wd_dot) / dt
            w_dot = (w - self._w) / dt
        else:
            wd_dot = wd_ddot = w_dot = 0.0
        eta = wd_ddot + c.kd * (wd_dot - w_dot) + c.kp * (w_d - w)
        self._t, self._wd, self._wd_dot, self._w = t, w_d, wd_dot, w
        return (eta + c.a * w_dot + c.b * w) / c.k


def engine_line(cfg: CoreSettings) -> str:
    """The line a run prints once at its start: ``fusion cycle: python (<why>)``."""
    engine, why = fusion_engine(cfg)
    return f"fusion cycle: {engine} ({why})"


class FusionCore:
    """Holds every block of the architecture and runs one cycle per ``step``.

    ``use_c``: run the cycle in C (None: when ``fusion_engine`` says it can) or in the Python
    blocks (False); True without the extension, or for a configuration the C does not
    implement, raises RuntimeError. A controller or fusion method that names nothing raises
    PluginError (a ValueError) naming the key.
    """

    def __init__(self, cfg: CoreSettings, sonar_poses: SonarGeometry | Sequence[Any],
                 use_c: bool | None = None) -> None:
        self.cfg = cfg
        self._geo = (
            sonar_poses if isinstance(sonar_poses, SonarGeometry) else SonarGeometry(sonar_poses)
        )
        self._fuzzy = FuzzyCovariances(cfg.fuzzy)
        cc = cfg.controllers
        self._controllers = build_controllers(cfg.fusion.controllers, cc)
        self.names: tuple[str, ...] = tuple(c.name for c in self._controllers)
        twice = sorted({n for n in self.names if self.names.count(n) > 1})
        if twice:
            raise PluginError(f"fusion.controllers: two controllers named {twice}")
        known = set(self.names) | set(CONTROLLER_NAMES)
        bad = [n for n in cfg.supervisor.never_eliminate if n not in known]
        if bad:
            raise PluginError(f"supervisor.never_eliminate: unknown controller names {bad}")
        sub = (cc.corridor, cc.goal, cc.avoid, cc.wall)
        self._scale_v = tuple(s.r_scale_v for s in sub)
        self._scale_w = tuple(s.r_scale_w for s in sub)
        self._supervisor = Supervisor(cfg.supervisor, self.names)
        self._fuser = make_fuser(cfg, self.names)
        self._inv = InverseDynamics(cfg.inverse_dynamics) if cfg.inverse_dynamics.enabled else None
        self._goal: tuple[float, float] = (0.0, 0.0)
        self._cycle = 0
        self._waypoint = -1
        engine, self.engine_reason = fusion_engine(cfg, use_c)
        module = CYCLE.module if use_c is None else built(_CYCLE_MODULE)
        self._engine = (module.Engine(self._engine_params(), CycleRecord, ControllerOutput,
                                      CONTROLLER_NAMES)
                        if engine == "c" and module is not None else None)

    @property
    def uses_c(self) -> bool:
        """Whether ``step`` runs in C."""
        return self._engine is not None

    @property
    def engine(self) -> str:
        """``"c"`` or ``"python"``: which cycle ``step`` runs (``engine_reason`` says why)."""
        return "c" if self._engine is not None else "python"

    def describe_engine(self) -> str:
        """One line for the start of a run: ``fusion cycle: python (<why>)``."""
        return f"fusion cycle: {self.engine} ({self.engine_reason})"

    def _engine_params(self) -> dict[str, Any]:
        """The C engine's constants, taken from the Python blocks (the same doubles)."""
        cfg = self.cfg
        params: dict[str, Any] = perception_constants(self._geo, cfg.perception)
        params.update(self._fuzzy.constants())
        for c in self._controllers:
            params.update(c.constants())  # type: ignore[attr-defined]  # the built-ins only
        sup, dif, fusion, inv = cfg.supervisor, cfg.dif, cfg.fusion, cfg.inverse_dynamics
        params.update({
            "reverse_margin": REVERSE_MARGIN_RAD,
            "scale_v": self._scale_v, "scale_w": self._scale_w,
            "abrupt_relative": float(sup.abrupt_mode == "relative"),
            "abrupt_delta": sup.abrupt_delta, "abrupt_ratio": sup.abrupt_ratio,
            "growth_eps": sup.growth_eps, "lowpass_alpha": sup.lowpass_alpha,
            "gradual_cycles": float(sup.gradual_cycles),
            "protected_mask": float(sum(1 << k for k, n in enumerate(CONTROLLER_NAMES)
                                        if n in sup.never_eliminate)),
            "method": float(_METHODS.index(fusion.method)),
            "dif_memory": float(dif.memory), "dif_q_v": dif.q_v, "dif_q_w": dif.q_w,
            "priority_order": tuple(float(k) for k in
                                    priority_order(fusion.priority, CONTROLLER_NAMES)),
            "priority_r_half": fusion.priority_r_half,
            "inverse_dynamics": float(inv.enabled),
            "inv_k": inv.k, "inv_a": inv.a, "inv_b": inv.b, "inv_kp": inv.kp, "inv_kd": inv.kd,
        })
        return params

    def start_leg(self, waypoint: int, new_phase: bool = True) -> None:
        """A route's waypoint becomes R2's objective and records carry ``waypoint`` (0-based);
        with ``new_phase`` the supervisor starts a new phase (no energy history, no
        eliminations). The first leg of a mission needs none: the supervisor is fresh."""
        self._waypoint = int(waypoint)
        if new_phase:
            if self._engine is not None:
                self._engine.new_phase()
            else:
                self._supervisor.new_phase()

    def set_goal(self, xy_mm: tuple[float, float]) -> None:
        """Set the goal (mm, odometry frame) used when ``step`` gets no goal."""
        self._goal = (float(xy_mm[0]), float(xy_mm[1]))

    def reset(self) -> None:
        """Clear supervisor, fuser, inverse-dynamics history and the cycle counter (the active
        waypoint stays)."""
        if self._engine is not None:
            self._engine.reset()
        else:
            self._supervisor.reset()
            self._fuser.reset()
            if self._inv is not None:
                self._inv.reset()
        self._cycle = 0

    def step(
        self,
        t: float,
        x_mm: float,
        y_mm: float,
        th_rad: float,
        v_mm_s: float,
        w_deg_s: float,
        ranges_mm: np.ndarray | Sequence[float],
        goal_xy_mm: tuple[float, float] | None = None,
    ) -> CycleRecord:
        """Run one cycle on the decoded state (mm, rad, mm/s, deg/s; ranges mm, inf/nan).

        ``goal_xy_mm`` (mm) replaces the current goal when given. ``compute_s``/``late`` of the
        record are 0/False: the loop fills them.
        """
        if goal_xy_mm is not None:
            self.set_goal(goal_xy_mm)
        goal = self._goal
        if self._engine is not None:
            record: CycleRecord = self._engine.step(
                self._cycle, t, x_mm, y_mm, th_rad, v_mm_s, w_deg_s, ranges_mm, goal[0], goal[1],
                self._waypoint)
            self._cycle += 1
            return record
        percept = perceive(ranges_mm, self._geo, self.cfg.perception)
        fuzzy_r = self._fuzzy.evaluate(percept.d_min_mm, percept.d_left_mm, percept.d_right_mm)
        pose = Pose(x_mm, y_mm, th_rad)
        cmds = [c.command(percept, pose, goal) for c in self._controllers]
        decision = self._supervisor.update(
            [c.energy for c in cmds], [c.in_context for c in cmds]
        )
        elim = decision.eliminated
        outs: list[ControllerOutput] = []
        fuse_in: list[tuple[float, float, float, float]] = []
        for k, name in enumerate(self.names):
            c = cmds[k]
            active = c.in_context and name not in elim
            r_v, r_w = (self._controllers[k].covariance(percept, fuzzy_r) if active
                        else (_INF, _INF))
            fuse_in.append((c.v_mm_s, c.w_deg_s, r_v, r_w))
            outs.append(
                ControllerOutput(
                    name, c.v_mm_s, c.w_deg_s, c.energy, c.in_context, r_v, r_w, active
                )
            )
        v, w = self._fuser.fuse(fuse_in)
        cc = self.cfg.controllers
        v = clip(v, -cc.v_max_mm_s, cc.v_max_mm_s)
        w = clip(w, -cc.w_max_deg_s, cc.w_max_deg_s)
        if self._inv is not None:
            w = clip(self._inv.command(t, w, w_deg_s), -cc.w_max_deg_s, cc.w_max_deg_s)
        record = CycleRecord(
            cycle=self._cycle,
            t=t,
            x_mm=x_mm,
            y_mm=y_mm,
            th_rad=th_rad,
            goal_x_mm=goal[0],
            goal_y_mm=goal[1],
            d_min_mm=percept.d_min_mm,
            d_left_mm=percept.d_left_mm,
            d_right_mm=percept.d_right_mm,
            fuzzy_r=fuzzy_r,
            controllers=tuple(outs),
            fused_v_mm_s=v,
            fused_w_deg_s=w,
            total_energy=decision.total_energy,
            phase=decision.phase,
            phase_changed=decision.phase_changed,
            eliminated=tuple(n for n in self.names if n in elim),
            compute_s=0.0,
            late=False,
            notes=decision.reasons,
            waypoint=self._waypoint,
        )
        self._cycle += 1
        return record
