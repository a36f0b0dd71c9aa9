"""Configuration reaches the driver and the emulator whole: every `link` key is a driver
setting of the same name, and every fault setting has the `p2dx sim` option that sets it."""

from __future__ import annotations

import dataclasses

from fusion_runtime.cli.main import build_parser
from fusion_runtime.cli.sim import FAULT_OPTIONS, emulator_settings
from fusion_runtime.config import Config, LinkConfig, RobotConfig
from fusion_runtime.mission import driver_settings
from sim_device.faults import FaultSettings


def test_every_link_key_reaches_the_driver_with_its_value() -> None:
    link = LinkConfig(baud=38400, sync_timeout_s=0.7, sync_retries=3, config_window_s=0.9,
                      sip_timeout_s=1.7, pulse_interval_s=0.4, enable_motors=False, sonar=False,
                      trans_accel_mm_s2=321.0, trans_decel_mm_s2=432.0, rot_accel_deg_s2=55.0,
                      rot_decel_deg_s2=66.0, trans_vel_max_mm_s=777.0, rot_vel_max_deg_s=88.0,
                      connect_timeout_s=5.5, open_timeout_s=0.6, verify_retries=1, clock="wall")
    cfg = Config(link=link, robot=RobotConfig(subtype="p3dx", params={"dist_conv": 0.5}))
    got = driver_settings(cfg)
    for name in LinkConfig.model_fields:
        assert getattr(got, name) == getattr(link, name), name
    assert got.subtype == "p3dx" and got.params_overrides == {"dist_conv": 0.5}


def test_every_fault_setting_has_its_option_and_the_option_sets_it() -> None:
    fields = {f.name for f in dataclasses.fields(FaultSettings)}
    assert {name for name, _ in FAULT_OPTIONS} == fields
    argv = ["sim", "--corrupt", "0.01", "--drop", "0.02", "--stall-ms", "30", "--stall-every",
            "4", "--close-after", "5", "--reopen-after", "6", "--reset-after", "7",
            "--motors-off-at", "8", "--motors-on-at", "9", "--jam-at", "10", "--jam-for", "11"]
    faults = emulator_settings(build_parser().parse_args(argv)).faults
    assert dataclasses.astuple(faults) == (0.01, 0.02, 30.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0,
                                           10.0, 11.0)
