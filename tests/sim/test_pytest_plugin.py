"""The integrators' pytest plugin: the example of docs/testing-your-client.md runs as a user's
test, from a folder outside the repository, with the plugin found through the installed
package's entry point; and the fixtures' robots answer a real client on a pty and on TCP."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from p2dx_bridge.driver import Driver, DriverSettings
from sim_device.pytest_plugin import PioneerFactory

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "testing-your-client.md"


def _example() -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## An example with plain pyserial", 1)[1]
    block = re.search(r"```python\n(.*?)```", section, re.S)
    assert block is not None
    return block.group(1)


def test_the_documented_example_passes_outside_the_repository(tmp_path: Path) -> None:
    outside = tmp_path / "my-project"
    outside.mkdir()
    (outside / "test_my_client.py").write_text(_example(), encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "test_my_client.py"], cwd=outside, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r"\b1 passed\b", proc.stdout), proc.stdout


@pytest.mark.parametrize("link", ["pty", "tcp"])
def test_a_factory_robot_answers_the_driver(tmp_path: Path, link: str) -> None:
    factory = PioneerFactory(tmp_path)
    try:
        robot = factory(world="corridor", link=link, clock="lockstep", seed=3)
        assert robot.port.startswith("socket://127.0.0.1:") == (link == "tcp")
        with Driver(robot.port, DriverSettings(enable_motors=False)) as driver:
            info = driver.connect()
            assert info.robot_class == "Pioneer"
            for _ in range(5):
                driver.wait_sip(2.0)
        rows = robot.truth()
        assert rows and rows[-1]["collisions"] == 0
        x, y, _ = robot.true_pose
        assert abs(rows[-1]["x_mm"] - x) < 1e-6 and abs(rows[-1]["y_mm"] - y) < 1e-6
    finally:
        factory.close()


def test_the_marker_configures_the_fixture(tmp_path: Path) -> None:
    (tmp_path / "test_marker.py").write_text(
        "import pytest\n\n\n"
        "@pytest.mark.p2dx_emulator(world='wall', link='tcp', clock=4.0)\n"
        "def test_it(emulated_pioneer):\n"
        "    assert emulated_pioneer.port.startswith('socket://127.0.0.1:')\n"
        "    assert emulated_pioneer.emulator.settings.world == 'wall'\n", encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "test_marker.py"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and re.search(r"\b1 passed\b", proc.stdout), proc.stdout
