"""One full control cycle of the paper's architecture: ``FusionCore.step`` -> ``CycleRecord``.

perceive -> fuzzy R1..R4 -> four controllers -> supervisor (eliminated: R = inf) -> fuser ->
clip to v_max / w_max -> optional inverse-dynamics compensation of the w channel (eq. 3-5).

The cycle runs in C (``_cycle.c``) when the extension is built: the same float operations as
the Python blocks, which stay the reference and build the C engine's constants, so a record
is the same bits either way (docs/fusion.md). ``P2DX_PYTHON_CORE=1`` keeps it in Python.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from fusion_runtime.fusion.controllers import (
    AvoidController,
    CorridorController,
    GoalController,
    Pose,
    WallController,
)
from fusion_runtime.fusion.controllers.base import REVERSE_MARGIN_RAD, clip
from fusion_runtime.fusion.fusion_methods import make_fuser
from fusion_runtime.fusion.fuzzy import FuzzyCovariances
from fusion_runtime.fusion.perception import SonarGeometry, perceive, perception_constants
from fusion_runtime.fusion.settings import CONTROLLER_NAMES, CoreSettings, InverseDynamicsConfig
from fusion_runtime.fusion.supervisor import Supervisor
from fusion_runtime.records import ControllerOutput, CycleRecord

_Engine: type[Any] | None
try:  # the cycle in C (fusion_runtime/fusion/_cycle.c), built by the install if it can
    from fusion_runtime.fusion._cycle import Engine as _Engine
except ImportError:  # pragma: no cover - an install without a C compiler
    _Engine = None

__all__ = ["InverseDynamics", "FusionCore", "C_CORE"]

_INF = math.inf
#: the C cycle is built and not turned off (P2DX_PYTHON_CORE=1: the Python blocks, to compare)
C_CORE: bool = _Engine is not None and os.environ.get("P2DX_PYTHON_CORE", "") in ("", "0")
_METHODS = ("dif", "weighted", "winner", "mean", "priority")  # the C engine's method numbers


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


class FusionCore:
    """Holds every block of the architecture and runs one cycle per ``step``.

    ``use_c``: run the cycle in C (the default when the extension is built, see ``C_CORE``)
    or in the Python blocks; True without the extension raises RuntimeError.
    """

    def __init__(self, cfg: CoreSettings, sonar_poses: SonarGeometry | Sequence[Any],
                 use_c: bool | None = None) -> None:
        self.cfg = cfg
        self._geo = (
            sonar_poses if isinstance(sonar_poses, SonarGeometry) else SonarGeometry(sonar_poses)
        )
        self._fuzzy = FuzzyCovariances(cfg.fuzzy)
        cc = cfg.controllers
        self._controllers = (
            CorridorController(cc), GoalController(cc), AvoidController(cc), WallController(cc)
        )
        sub = (cc.corridor, cc.goal, cc.avoid, cc.wall)
        self._scale_v = tuple(s.r_scale_v for s in sub)
        self._scale_w = tuple(s.r_scale_w for s in sub)
        self._supervisor = Supervisor(cfg.supervisor, CONTROLLER_NAMES)
        self._fuser = make_fuser(cfg)
        self._inv = InverseDynamics(cfg.inverse_dynamics) if cfg.inverse_dynamics.enabled else None
        self._goal: tuple[float, float] = (0.0, 0.0)
        self._cycle = 0
        self._waypoint = -1
        if use_c and _Engine is None:
            raise RuntimeError("the C fusion cycle (fusion_runtime.fusion._cycle) is not built")
        self._engine = (_Engine(self._engine_params(), CycleRecord, ControllerOutput,
                                CONTROLLER_NAMES)
                        if (C_CORE if use_c is None else use_c) and _Engine is not None else None)

    @property
    def uses_c(self) -> bool:
        """Whether ``step`` runs in C."""
        return self._engine is not None

    def _engine_params(self) -> dict[str, Any]:
        """The C engine's constants, taken from the Python blocks (the same doubles)."""
        cfg = self.cfg
        params: dict[str, Any] = perception_constants(self._geo, cfg.perception)
        params.update(self._fuzzy.constants())
        for c in self._controllers:
            params.update(c.constants())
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
            "priority_order": tuple(float(CONTROLLER_NAMES.index(n)) for n in fusion.priority),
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
        for k, name in enumerate(CONTROLLER_NAMES):
            c = cmds[k]
            active = c.in_context and name not in elim
            r_v = fuzzy_r[k] * self._scale_v[k] if active else _INF
            r_w = fuzzy_r[k] * self._scale_w[k] if active else _INF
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
            eliminated=tuple(n for n in CONTROLLER_NAMES if n in elim),
            compute_s=0.0,
            late=False,
            notes=decision.reasons,
            waypoint=self._waypoint,
        )
        self._cycle += 1
        return record
