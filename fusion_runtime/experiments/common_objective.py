"""`p2dx demo --scenario common-objective`: the paper's Section III.A on the emulator — corridor
controllers with the same objective on independently noisy sonar sensing, their ω fused by a
memoryless DIF, ultimate errors against a ground-truth ω*, and the ultimate bound of eq. (24).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from fusion_runtime.config import Config, ControllersConfig, CorridorConfig, PerceptionConfig
from fusion_runtime.experiments.office import DemoOptions
from fusion_runtime.fusion.controllers import CorridorController, Pose
from fusion_runtime.fusion.information_filter import InformationFilter
from fusion_runtime.fusion.perception import CorridorEstimate, Percept, SonarGeometry, perceive
from fusion_runtime.fusion.stability import fused_error_variance, ultimate_bound
from fusion_runtime.mission import driver_settings
from fusion_runtime.report.jsonl import to_jsonable
from p2dx_bridge.driver import Driver
from p2dx_bridge.errors import LinkLost, TransportError
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions, Server

__all__ = [
    "SensorSpec",
    "ScenarioParams",
    "ErrorStats",
    "SensedCorridorController",
    "law_omega",
    "nominal_ranges",
    "fuse_omega",
    "error_statistics",
    "summarize",
    "delta_eta",
    "run_common_objective",
]

FloatArray = NDArray[np.float64]
_NAN = math.nan
_PNG_META: dict[str, str | None] = {"Software": None}


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """One controller's sensing: which wall(s) it sees, with which (front, rear) disc pairs,
    and the std (mm) of the Gaussian noise added to each of its range readings."""

    name: str
    mode: str  # "left", "right" or "both": the walls it estimates the axis from
    noise_mm: float
    left_pair: tuple[int, int] = (0, 15)
    right_pair: tuple[int, int] = (7, 8)

    @property
    def discs(self) -> tuple[int, ...]:
        """The sonar discs this controller reads."""
        return _MODE_WALLS[self.mode](self)


@dataclass(frozen=True, slots=True)
class ScenarioParams:
    """Every tunable of the scenario (mm, mm/s, deg, s)."""

    duration_s: float = 18.0
    v_mm_s: float = 250.0
    start_x_mm: float = 0.0
    offset_mm: float = 300.0  # start: left of the centre line
    heading_deg: float = 5.0  # start heading error (CCW)
    axis_y_mm: float = 0.0  # corridor centre line (world "corridor": y = 0)
    corridor_width_mm: float = 2000.0  # known to the single-wall controllers
    sonar_noise_mm: float = 5.0  # the emulator's own sonar noise, shared by all controllers
    sensors: tuple[SensorSpec, ...] = (
        SensorSpec("left", "left", 15.0),
        SensorSpec("right", "right", 25.0),
        SensorSpec("both", "both", 20.0),
    )
    settle_fraction: float = 0.4  # the first 40 % of the cycles are the transient
    theta: float = 0.5  # θ of eq. (22)
    jacobian_step_mm: float = 1.0
    sip_wait_s: float = 0.3  # no SIP within this: resend the command (keeps lockstep going)
    max_wall_s: float = 120.0


@dataclass(frozen=True, slots=True)
class ErrorStats:
    """Ultimate error of one source against ω* (deg/s) and its eq. (24) bound.

    ``predicted_std`` = sqrt(R) of the variance mapping; ``delta_eta_max`` (deg/s³) is the
    largest |ë + kd ė + kp e| after the transient; ``b``/``b_printed`` from ultimate_bound."""

    n: int
    mean: float
    std: float
    max_abs: float
    predicted_std: float
    delta_eta_max: float
    b: float
    b_printed: float


def _left(s: SensorSpec) -> tuple[int, ...]:
    return s.left_pair


def _right(s: SensorSpec) -> tuple[int, ...]:
    return s.right_pair


def _both(s: SensorSpec) -> tuple[int, ...]:
    return s.left_pair + s.right_pair


_MODE_WALLS: dict[str, Callable[[SensorSpec], tuple[int, ...]]] = {
    "left": _left, "right": _right, "both": _both,
}


def _axis_left(p: Percept, width: float) -> tuple[float, float] | None:
    w = p.wall_left
    return None if w is None else (w.distance_mm - 0.5 * width, w.angle_rad)


def _axis_right(p: Percept, width: float) -> tuple[float, float] | None:
    w = p.wall_right
    return None if w is None else (0.5 * width - w.distance_mm, w.angle_rad)


def _axis_both(p: Percept, width: float) -> tuple[float, float] | None:
    wl, wr = p.wall_left, p.wall_right
    if wl is None or wr is None:
        return None
    return 0.5 * (wl.distance_mm - wr.distance_mm), 0.5 * (wl.angle_rad + wr.angle_rad)


_FAR_DOWN_AXIS_MM = 1.0e9  # a goal 'at infinity' along the corridor axis

# (q mm, + = axis on the robot's left; ψ rad, axis direction relative to the heading)
_AXIS_ESTIMATORS: dict[str, Callable[[Percept, float], tuple[float, float] | None]] = {
    "left": _axis_left, "right": _axis_right, "both": _axis_both,
}


def law_omega(law: CorridorController, q_mm: float, psi_rad: float, width_mm: float) -> float:
    """ω (deg/s) of the R1 corridor law (controllers/corridor.py) for axis offset and angle.

    The law is goal-directed; the goal is placed far down the axis (robot frame) so the
    corridor stays in context and its forward sense (``psi_rad``) is the one followed.
    """
    cor = CorridorEstimate(width_mm, q_mm, psi_rad)
    p = Percept(_NAN, _NAN, _NAN, _NAN, _NAN, _NAN, 0.0, None, None, cor)
    goal = (_FAR_DOWN_AXIS_MM * math.cos(psi_rad), _FAR_DOWN_AXIS_MM * math.sin(psi_rad))
    return law.command(p, Pose(0.0, 0.0, 0.0), goal).w_deg_s


class SensedCorridorController:
    """The R1 law on one sensing channel: ranges -> (+ own noise) -> axis estimate -> ω.

    ``R`` (deg²/s²) maps the range noise to ω: R = (σ_i² + σ_emu²)·Σ_k (∂ω/∂r_k)², the
    gradient taken by central differences at the nominal ranges (robot on the axis, parallel).
    """

    __slots__ = ("spec", "R", "_law", "_geo", "_pcfg", "_width", "_rng", "_discs")

    def __init__(self, spec: SensorSpec, law: CorridorController, geo: SonarGeometry,
                 width_mm: float, rng: np.random.Generator, shared_noise_mm: float,
                 step_mm: float) -> None:
        if spec.mode not in _AXIS_ESTIMATORS:
            raise ValueError(f"sensor {spec.name}: mode must be one of "
                             f"{sorted(_AXIS_ESTIMATORS)}, got {spec.mode!r}")
        self.spec = spec
        self._law = law
        self._geo = geo
        self._pcfg = PerceptionConfig(left_wall_pair=spec.left_pair, right_wall_pair=spec.right_pair)
        self._width = width_mm
        self._rng = rng
        self._discs = np.array(spec.discs, dtype=int)
        nominal = nominal_ranges(geo, width_mm)
        grad = []
        for k in spec.discs:
            hi, lo = nominal.copy(), nominal.copy()
            hi[k] += step_mm
            lo[k] -= step_mm
            grad.append((self.omega_clean(hi) - self.omega_clean(lo)) / (2.0 * step_mm))
        self.R = (spec.noise_mm**2 + shared_noise_mm**2) * float(np.sum(np.square(grad)))

    def omega_clean(self, ranges_mm: FloatArray) -> float:
        """ω (deg/s) from these ranges without added noise; nan when the walls are not seen."""
        est = _AXIS_ESTIMATORS[self.spec.mode](perceive(ranges_mm, self._geo, self._pcfg),
                                               self._width)
        return _NAN if est is None else law_omega(self._law, est[0], est[1], self._width)

    def omega(self, ranges_mm: FloatArray) -> float:
        """ω (deg/s) on this controller's own noisy copy of its readings."""
        noisy = np.array(ranges_mm, dtype=float)
        noisy[self._discs] += self._rng.normal(0.0, self.spec.noise_mm, len(self._discs))
        return self.omega_clean(noisy)


def nominal_ranges(geo: SonarGeometry, width_mm: float) -> FloatArray:
    """Ranges (mm) along each disc axis to the walls y = ±width/2, robot on the axis, θ = 0."""
    out = np.full(geo.n, math.inf)
    for k in range(geo.n):
        s = geo.s[k]
        if abs(s) > 1e-6:
            out[k] = (0.5 * width_mm - math.copysign(1.0, s) * geo.y[k]) / abs(s)
    return out


def fuse_omega(omegas: Sequence[float], variances: Sequence[float]) -> tuple[float, float]:
    """Memoryless DIF on the ω channel: inverse-variance mean and its variance (deg/s, deg²/s²).

    A nan output (controller out of context) enters with R = inf. Returns (nan, inf) when no
    controller contributes.
    """
    R = [math.inf if w != w else r for w, r in zip(omegas, variances, strict=False)]  # noqa: N806
    z = [0.0 if w != w else w for w in omegas]
    if all(r == math.inf for r in R):
        return _NAN, math.inf
    filt = InformationFilter(1.0, memory=False)
    return filt.step(z, R), fused_error_variance(R)


def delta_eta(e: FloatArray, dt_s: float, kp: float, kd: float) -> FloatArray:
    """Δη̂ = ë + kd ė + kp e (deg/s³) by central differences; length len(e) - 2."""
    e = np.asarray(e, dtype=float)
    if e.size < 3:
        return np.zeros(0)
    dd = (e[2:] - 2.0 * e[1:-1] + e[:-2]) / dt_s**2
    d = (e[2:] - e[:-2]) / (2.0 * dt_s)
    return np.asarray(dd + kd * d + kp * e[1:-1], dtype=float)


def error_statistics(errors: FloatArray, dt_s: float, kp: float, kd: float, theta: float,
                     predicted_var: float) -> ErrorStats:
    """Statistics of one ultimate-error series (deg/s, equally spaced by ``dt_s``).

    nan samples are dropped for mean/std/max; Δη̂ uses only runs without nan.
    Raises ValueError when no finite sample is left.
    """
    e = np.asarray(errors, dtype=float)
    fin = e[np.isfinite(e)]
    if fin.size == 0:
        raise ValueError("no finite error samples")
    de = delta_eta(e, dt_s, kp, kd)
    de = de[np.isfinite(de)]
    d_max = float(np.max(np.abs(de))) if de.size else 0.0
    bound = ultimate_bound(kp, kd, theta, d_max)
    return ErrorStats(int(fin.size), float(np.mean(fin)), float(np.std(fin)),
                      float(np.max(np.abs(fin))), math.sqrt(predicted_var), d_max,
                      bound.b, bound.b_printed)


def summarize(series: Mapping[str, FloatArray], reference: FloatArray,
              variances: Mapping[str, float], dt_s: float, settle_fraction: float,
              kp: float, kd: float, theta: float) -> dict[str, ErrorStats]:
    """ErrorStats per source over the cycles after the first ``settle_fraction`` of them."""
    start = int(math.floor(settle_fraction * len(reference)))
    ref = np.asarray(reference, dtype=float)[start:]
    return {name: error_statistics(np.asarray(s, dtype=float)[start:] - ref, dt_s, kp, kd,
                                   theta, variances[name])
            for name, s in series.items()}


# ----------------------------------------------------------------------------- the run


@dataclass(slots=True)
class _Trace:
    t: list[float] = field(default_factory=list)
    y_mm: list[float] = field(default_factory=list)
    th_deg: list[float] = field(default_factory=list)
    ref: list[float] = field(default_factory=list)
    fused: list[float] = field(default_factory=list)
    cmd: list[int] = field(default_factory=list)
    omegas: dict[str, list[float]] = field(default_factory=dict)


def _drive(driver: Driver, emu: Emulator, ctrls: Sequence[SensedCorridorController],
           law: CorridorController, p: ScenarioParams) -> _Trace:
    tr = _Trace(omegas={c.spec.name: [] for c in ctrls})
    variances = [c.R for c in ctrls]
    v = int(round(p.v_mm_s))
    rvel = 0
    wall_end = time.monotonic() + p.max_wall_s
    t0 = emu.t
    while time.monotonic() < wall_end:
        sip = driver.wait_sip(p.sip_wait_s)
        if sip is None or driver.state is None:
            driver.drive(v, rvel)
            continue
        t = emu.t - t0
        if t > p.duration_s:
            break
        x, y, th = emu.robot.true_pose
        ref = law_omega(law, p.axis_y_mm - y, -th, p.corridor_width_mm)
        ranges = np.array(driver.state.ranges_mm, dtype=float)
        ws = [c.omega(ranges) for c in ctrls]
        fused, _ = fuse_omega(ws, variances)
        if fused == fused:
            rvel = int(round(fused))
        driver.drive(v, rvel)
        tr.t.append(t)
        tr.y_mm.append(y)
        tr.th_deg.append(math.degrees(th))
        tr.ref.append(ref)
        tr.fused.append(fused)
        tr.cmd.append(rvel)
        for c, w in zip(ctrls, ws, strict=False):
            tr.omegas[c.spec.name].append(w)
    return tr


def _plot(out: Path, tr: _Trace, settle_t: float) -> Path:
    fig = Figure(figsize=(9.0, 6.0))
    ax_w, ax_e = fig.subplots(2, 1, sharex=True)
    t = np.array(tr.t)
    ref = np.array(tr.ref)
    for name, ws in tr.omegas.items():
        ax_w.plot(t, ws, lw=0.6, alpha=0.6, label=name)
        ax_e.plot(t, np.array(ws) - ref, lw=0.6, alpha=0.6, label=f"{name} − ω*")
    ax_w.plot(t, tr.fused, color="black", lw=1.2, label="fused ω̂")
    ax_w.plot(t, ref, color="tab:red", lw=1.2, ls="--", label="ω* (truth)")
    ax_e.plot(t, np.array(tr.fused) - ref, color="black", lw=1.2, label="ω̂ − ω*")
    for ax in (ax_w, ax_e):
        ax.axvline(settle_t, color="grey", ls=":", lw=1)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax_w.set_ylabel("ω (deg/s)")
    ax_e.set_ylabel("error (deg/s)")
    ax_e.set_xlabel("t (s, simulated)")
    ax_w.set_title("Common objective: corridor controllers fused by the DIF (Section III.A)")
    fig.tight_layout()
    FigureCanvasAgg(fig)
    path = out / "common_objective.png"
    fig.savefig(path, dpi=110, metadata=_PNG_META)
    return path


def _table(stats: Mapping[str, ErrorStats], variances: Mapping[str, float]) -> str:
    head = (f"{'source':<8} {'R deg²/s²':>10} {'σ pred':>7} {'mean':>7} {'std':>7} "
            f"{'max|e|':>7} {'|Δη̂|max':>9} {'b (eq.24)':>10}")
    rows = [head, "-" * len(head)]
    for name, s in stats.items():
        rows.append(f"{name:<8} {variances[name]:>10.3f} {s.predicted_std:>7.3f} {s.mean:>7.3f} "
                    f"{s.std:>7.3f} {s.max_abs:>7.3f} {s.delta_eta_max:>9.1f} {s.b:>10.1f}")
    return "\n".join(rows)


def run_common_objective(opts: DemoOptions, params: ScenarioParams | None = None) -> int:
    """Run the scenario, print the table, write ``common_objective.{json,png}`` to
    ``opts.out_dir``; 0 when the fused error's std is below every controller's, else 1.

    The world is always "corridor"; ``opts.seed`` seeds the emulator and every noise stream.
    """
    p = params or ScenarioParams()
    cfg = opts.cfg or Config()
    cc = cfg.controllers
    law = CorridorController(ControllersConfig(
        v_max_mm_s=cc.v_max_mm_s, w_max_deg_s=cc.w_max_deg_s,
        corridor=CorridorConfig(k_psi=cc.corridor.k_psi, e0_mm=cc.corridor.e0_mm,
                                v_mm_s=p.v_mm_s)))
    settings = EmulatorSettings(world="corridor", pose=(p.start_x_mm, p.axis_y_mm + p.offset_mm,
                                                        p.heading_deg),
                                seed=opts.seed, sonar_noise_mm=p.sonar_noise_mm)
    emu = Emulator(settings)
    geo = SonarGeometry(emu.params.sonar_poses)
    ctrls = [SensedCorridorController(s, law, geo, p.corridor_width_mm,
                                      np.random.default_rng([opts.seed, i]), p.sonar_noise_mm,
                                      p.jacobian_step_mm)
             for i, s in enumerate(p.sensors)]
    server = Server(emu, ServeOptions(lockstep=not opts.realtime, lockstep_timeout_s=0.5))
    th = threading.Thread(target=server.run, name="emulator-common-objective", daemon=True)
    th.start()
    driver = Driver(server.pty_path or "", driver_settings(cfg))
    try:
        driver.connect()
        tr = _drive(driver, emu, ctrls, law, p)
    except (LinkLost, TransportError) as exc:
        print(f"p2dx demo --scenario common-objective: {exc}")
        return 1
    finally:
        driver.close()
        server.stop()
        th.join(timeout=5)
        server.close()
    if len(tr.t) < 10:
        print(f"p2dx demo --scenario common-objective: only {len(tr.t)} cycles recorded")
        return 1
    dt = emu.settings.sip_period_s
    variances = {c.spec.name: c.R for c in ctrls}
    variances["fused"] = fused_error_variance(c.R for c in ctrls)
    series = {name: np.array(ws) for name, ws in tr.omegas.items()}
    series["fused"] = np.array(tr.fused)
    ic = cfg.inverse_dynamics
    stats = summarize(series, np.array(tr.ref), variances, dt, p.settle_fraction, ic.kp, ic.kd,
                      p.theta)
    ok = all(stats["fused"].std < s.std for n, s in stats.items() if n != "fused")
    settle_t = tr.t[int(math.floor(p.settle_fraction * len(tr.t)))]
    out = opts.out_dir
    out.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {
        "scenario": "common-objective", "world": "corridor", "seed": opts.seed,
        "params": p, "gains": {"kp": ic.kp, "kd": ic.kd, "theta": p.theta, "Q": "identity",
                               "k_psi": cc.corridor.k_psi, "e0_mm": cc.corridor.e0_mm},
        "cycles": len(tr.t), "dt_s": dt, "settle_t_s": settle_t, "R_deg2_s2": variances,
        "stats": stats, "fused_std_below_all": ok,
        "final_offset_mm": tr.y_mm[-1] - p.axis_y_mm, "final_heading_deg": tr.th_deg[-1],
        "series": {"t": tr.t, "y_mm": tr.y_mm, "th_deg": tr.th_deg, "ref": tr.ref,
                   "fused": tr.fused, "rvel_cmd": tr.cmd, **tr.omegas},
    }
    (out / "common_objective.json").write_text(
        json.dumps(to_jsonable(doc), indent=1, sort_keys=True) + "\n", encoding="utf-8")
    _plot(out, tr, settle_t)
    if not opts.quiet:
        print(_table(stats, variances))
        print(f"fused std below every controller's: {ok}   cycles: {len(tr.t)}   "
              f"run folder: {out}")
    return 0 if ok else 1
