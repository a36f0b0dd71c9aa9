"""The paper's mathematics stands alone: importable and usable with Zenoh, matplotlib and
pyserial absent, as on a machine that only wants the fusion core."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from tests.support.imports import ROOT

BLOCKED = ("zenoh", "matplotlib", "serial", "mcap")

_PROGRAM = textwrap.dedent("""
    import importlib.abc, sys

    BLOCKED = {blocked!r}

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"blocked for this test: {{name}}")
            return None

    sys.meta_path.insert(0, Block())
    for name in BLOCKED:
        try:
            __import__(name)
        except ImportError:
            pass
        else:
            raise SystemExit(f"the block did not hold for {{name}}")

    import pkgutil
    import fusion_runtime.fusion as fusion
    for mod in pkgutil.walk_packages(fusion.__path__, "fusion_runtime.fusion."):
        importlib.import_module(mod.name)

    import numpy as np
    from fusion_runtime.config import Config
    from fusion_runtime.fusion.core import FusionCore
    from p2dx_bridge.params import params_for

    core = FusionCore(Config(), params_for("p2dx").sonar_poses)
    ranges = np.full(16, 3000.0)
    out = core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ranges, (12000.0, 5000.0))
    print("ok", out.fused_v_mm_s > 0, sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED))
""")


def test_fusion_core_runs_without_io_packages() -> None:
    proc = subprocess.run([sys.executable, "-c", _PROGRAM.format(blocked=BLOCKED)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok True []", proc.stdout
