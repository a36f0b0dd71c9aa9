"""The built C twins put back in place for a test, whatever P2DX_PURE_PYTHON says: the tests
that compare a C twin with its Python reference bit for bit run under the switch too."""

from __future__ import annotations

import pytest

from p2dx_records.accel import built

__all__ = ["use_built_c"]


def use_built_c(monkeypatch: pytest.MonkeyPatch, *twins: str) -> None:
    """Patch the module globals of ``twins`` ("steps", "emulator", "framing", "rays") with the
    built extensions; skips the test when one is not built."""
    for twin in twins:
        if twin == "steps":
            import sim_device.robot as robot_module

            mod = built("sim_device._steps")
            if mod is None:
                pytest.skip("sim_device._steps is not built")
            monkeypatch.setattr(robot_module, "_free_steps", mod.free_steps)
        elif twin == "emulator":
            import sim_device.device as device_module
            import sim_device.emulator as emulator_module
            import sim_device.sonar as sonar_module

            mod = built("sim_device._emulator")
            if mod is None:
                pytest.skip("sim_device._emulator is not built")
            monkeypatch.setattr(sonar_module, "_firings", mod.firings)
            monkeypatch.setattr(device_module, "_sip_values", mod.sip_values)
            monkeypatch.setattr(emulator_module, "_c_event_steps", mod.event_steps)
            monkeypatch.setattr(emulator_module, "_event_steps", mod.event_steps)
        elif twin == "framing":
            from p2dx_bridge import sip as sip_module

            mod = built("p2dx_bridge._framing")
            if mod is None:
                pytest.skip("p2dx_bridge._framing is not built")
            monkeypatch.setattr(sip_module, "_c_sip_frame", mod.sip_frame)
        else:
            raise ValueError(f"unknown twin {twin!r}")
