"""ARIA's ArMap (``mapcheck``) loads every built-in world and what dump_map writes, with the
lines and sector boxes we meant; it still rejects ``NumPoints: 0`` (the check can fail)."""

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import dump_map, load_map
from p2dx_maps.world import World, box_segments
from p2dx_maps.world_gen import random_office
from p2dx_maps.worlds import WORLDS, load_world
from tests.support.interop import aria_env, tool


def mapcheck(path: Path) -> tuple[int, int, int, list[tuple[str, float, float, float]]]:
    """(exit code, lines, points, [(type, x, y, th)]) as ARIA's ArMap read ``path``."""
    run = subprocess.run([str(tool("mapcheck")), str(path)], capture_output=True, text=True,
                         env=aria_env(), timeout=60)
    head = re.search(r"readFile=(\d) lines=(\d+) points=(\d+)", run.stdout)
    assert head, run.stdout + run.stderr
    objs = []
    for line in run.stdout.splitlines():
        if line.startswith("obj "):
            parts = line.split()
            objs.append((parts[1], float(parts[-3]), float(parts[-2]), float(parts[-1])))
    return run.returncode, int(head.group(2)), int(head.group(3)), objs


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_mapcheck_loads_every_builtin_world(name: str) -> None:
    world = load_world(name)
    rc, lines, points, objs = mapcheck(Path(WORLDS[name]))
    assert rc == 0
    assert lines == len(world.walls) and points == 0
    kinds = [k for k, *_ in objs]
    assert kinds.count("BoxObstacle") == len(world.obstacles) // 4
    assert kinds.count("RobotHome") == 1 and kinds.count("Goal") == (world.goal is not None)


def test_mapcheck_rejects_numpoints_zero(tmp_path: Path) -> None:
    text = Path(WORLDS["office"]).read_text()
    text = text.replace("Resolution: 50", "NumPoints: 0\nResolution: 50")
    bad = tmp_path / "numpoints0.map"
    bad.write_text(text)
    assert mapcheck(bad)[0] == 1


def test_dump_map_round_trip_through_aria(tmp_path: Path) -> None:
    """Rotated boxes and a random office: ARIA accepts the file, and our reader (which follows
    ARIA's corner convention) gets back the same segments."""
    boxes = np.concatenate([box_segments(3000, 1200, 500, 300, math.radians(30)),
                            box_segments(-2500, 700, 400, 400, math.radians(-70.5))])
    worlds = [World("rot", np.array([[-4000, -2000, 5000, -2000], [-4000, 3000, 5000, 3000]],
                                    float), boxes, (0.0, 0.0, 0.0), (4000.0, 0.0)),
              random_office(3)]
    for world in worlds:
        path = tmp_path / f"{world.name}.map"
        path.write_text(dump_map(world))
        rc, lines, _, objs = mapcheck(path)
        assert rc == 0 and lines == len(world.walls)
        assert sum(k == "BoxObstacle" for k, *_ in objs) == len(world.obstacles) // 4
        back = load_map(path)
        np.testing.assert_allclose(back.walls, world.walls, atol=0.5)  # whole mm in the file
        np.testing.assert_allclose(np.sort(back.obstacles, axis=0),
                                   np.sort(world.obstacles, axis=0), atol=1.0)
