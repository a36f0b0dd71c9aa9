"""Hand-made loop records with every field set, for telemetry, recorder and report tests."""

from __future__ import annotations

import math

from fusion_runtime.records import (
    CommandSample,
    ControllerOutput,
    CycleRecord,
    HealthSample,
    StateSample,
)

INF = math.inf


def make_state(t: float = 1.5) -> StateSample:
    return StateSample(t=t, x_mm=100.0, y_mm=-20.0, th_rad=0.5, v_mm_s=250.0, w_deg_s=-3.0,
                       left_mm_s=240.0, right_mm_s=260.0, battery_v=12.6, stall_left=False,
                       stall_right=True, motors_enabled=True,
                       sonar_mm=(INF, math.nan, 480.0) + (1000.0,) * 13)


def make_cycle(cycle: int = 7, t: float = 0.7) -> CycleRecord:
    ctrls = (
        ControllerOutput("corridor", 200.0, 1.0, 0.2, False, INF, INF, False),
        ControllerOutput("goal", 300.0, -5.0, 1.25, True, 10.0, 20.0, True),
        ControllerOutput("avoid", 120.0, 15.0, 0.5, True, 100.0, 50.0, True),
        ControllerOutput("wall", 250.0, 0.0, 0.1, True, 1000.0, 1000.0, True),
    )
    return CycleRecord(cycle=cycle, t=t, x_mm=1.0, y_mm=2.0, th_rad=0.1, goal_x_mm=12000.0,
                       goal_y_mm=5000.0, d_min_mm=INF, d_left_mm=800.0, d_right_mm=1200.0,
                       fuzzy_r=(INF, 10.0, 100.0, 1000.0), controllers=ctrls,
                       fused_v_mm_s=280.0, fused_w_deg_s=-2.5, total_energy=2.05, phase=1,
                       phase_changed=False, eliminated=("corridor",), compute_s=0.0004,
                       late=False, notes=("start",))


def make_command(cycle: int = 7, t: float = 0.7) -> CommandSample:
    return CommandSample(t=t, cycle=cycle, vel_mm_s=280, rvel_deg_s=-3)


def make_health(t: float = 2.0) -> HealthSample:
    return HealthSample(t=t, link="connected", sip_rate_hz=10.0, checksum_errors=1, resyncs=2,
                        skipped_bytes=3, cycle_p50_us=400.0, cycle_p99_us=900.0, late_cycles=0,
                        cycles=20, telemetry_dropped=0, rejected_inputs=4)
