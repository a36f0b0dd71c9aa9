"""The Foxglove view of an emulated mission: the runtime's belief (pose, sonar, fusion) next to
the emulator's truth, on the map the emulator runs in.

Glue only: the view itself is :mod:`fusion_runtime.telemetry.foxglove`; this module knows the
emulator (its world, sonar ring and true pose), which only experiments may import.
"""

from __future__ import annotations

import sys
from pathlib import Path

from fusion_runtime.telemetry.foxglove import VIZ_EXTRA_HINT, FoxgloveView, SceneSpec, open_view
from p2dx_maps.world import World
from sim_device.emulator import Emulator

__all__ = ["emulated_view"]


def emulated_view(robot: str, emu: Emulator, world: World, origin: tuple[float, float, float], *,
                  live: tuple[str, int] | None, record: Path | None,
                  quiet: bool = False, lockstep: bool = False) -> FoxgloveView | None:
    """A view of ``emu``'s mission (live and/or recorded), or None when none is asked for.
    ``lockstep``: the mission keeps no wall-clock pace, so the view holds every record (the
    loop waits for it) rather than drop some when it falls behind.

    A recording without the SDK stays JSON only; this is said once on stderr.
    """
    view = open_view(
        robot, live=live, record=record,
        scene=SceneSpec(walls=world.walls.tolist(), boxes=world.obstacles.tolist(), name=world.name),
        sonar_poses=[(p.x_mm, p.y_mm, p.th_deg) for p in emu.params.sonar_poses],
        origin=origin, truth=lambda: emu.robot.true_pose, lossless=lockstep,
    )
    if view is None and record is not None:
        print(f"p2dx: {record} gets the JSON channels only; for Foxglove channels: {VIZ_EXTRA_HINT}",
              file=sys.stderr)
    if view is not None and view.url is not None and not quiet:
        print(f"foxglove: live view on {view.url}", file=sys.stderr, flush=True)
    return view
