"""docs/extending.md end to end: its fifth controller and its fusion method, in a package
outside the repository, drive the office mission through `p2dx demo --config` with the C
extension built; the run says the Python cycle ran. A bad name is exit 2 naming the key."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from p2dx_records.accel import built

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "extending.md"
P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def _write_package(tmp_path: Path) -> None:
    """The doc's python blocks whose first line names a file of mypkg/, written there."""
    blocks = re.findall(r"```python\n(# (mypkg/\w+\.py)\n.*?)```", DOC.read_text(), re.S)
    assert {name for _, name in blocks} == {"mypkg/keep_right.py", "mypkg/fusers.py"}
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    for code, name in blocks:
        (tmp_path / name).write_text(code)


def _demo(tmp_path: Path, toml: str) -> tuple[subprocess.CompletedProcess[str], Path]:
    cfg = tmp_path / "ext.toml"
    cfg.write_text(toml)
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    env.pop("P2DX_PURE_PYTHON", None)  # the C extension is there and not asked away
    proc = subprocess.run([*P2DX, "demo", "--config", str(cfg), "--out", str(out), "--quiet",
                           "--no-telemetry"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    return proc, out


@pytest.mark.parametrize(("toml", "says"), [
    ('[fusion]\ncontrollers = ["corridor", "goal", "avoid", "wall", '
     '"mypkg.keep_right:KeepRightController"]\n',
     "controller 'mypkg.keep_right:KeepRightController' is not in the C cycle"),
    ('[fusion]\nmethod = "mypkg.fusers:WeightedMedianFuser"\n',
     "fusion method 'mypkg.fusers:WeightedMedianFuser' is not in the C cycle"),
], ids=["keep_right", "weighted_median"])
def test_the_extension_drives_the_office_mission_in_the_python_cycle(
        tmp_path: Path, toml: str, says: str) -> None:
    assert built("fusion_runtime.fusion._cycle") is not None  # the C is there, and not used
    _write_package(tmp_path)
    proc, out = _demo(tmp_path, toml)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("fusion cycle:")]
    assert lines == [f"fusion cycle: python ({says})"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["goal_reached"] and metrics["collisions"] == 0
    assert metrics["fusion_cycle"] == {"engine": "python", "reason": says}
    first = json.loads((out / "cycles.jsonl").read_text().splitlines()[0])
    names = [c["name"] for c in first["controllers"]]
    assert names == (["corridor", "goal", "avoid", "wall", "keep_right"] if "keep_right" in toml
                     else ["corridor", "goal", "avoid", "wall"])


def test_a_bad_controller_name_is_exit_2_naming_the_key(tmp_path: Path) -> None:
    proc, _ = _demo(tmp_path, '[fusion]\ncontrollers = ["corridor", "goal", "avoid", "wall", '
                              '"mypkg.dock:DockController"]\n')
    assert proc.returncode == 2, proc.stderr
    assert ("fusion.controllers[4]: Value error, cannot import 'mypkg.dock': "
            "No module named 'mypkg'") in proc.stderr
