"""`p2dx teleop` in a real terminal (a detached tmux session) against the fake service:
Up Up streams v = 100 mm/s, q sends a zero, exits 0 and streaming stops."""

from __future__ import annotations

import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.client.fake_service import FakeService
from tests.support.emulated import wait_for

P2DX = Path(sys.executable).parent / "p2dx"
TMUX = shutil.which("tmux")

pytestmark = [
    pytest.mark.skipif(TMUX is None, reason="tmux is not installed (apt-get install tmux)"),
    pytest.mark.skipif(not P2DX.exists(), reason=f"{P2DX} is not installed"),
]


@pytest.fixture
def tmux() -> Iterator[list[str]]:
    """The tmux command on a server of this test's own (its own socket), killed after."""
    assert TMUX is not None
    command = [TMUX, "-L", f"p2dx-test-{uuid.uuid4().hex[:8]}", "-f", "/dev/null"]
    try:
        yield command
    finally:
        subprocess.run([*command, "kill-server"], capture_output=True, timeout=10)


def _pane(tmux: list[str]) -> str:
    run = subprocess.run([*tmux, "capture-pane", "-p", "-t", "teleop"], capture_output=True,
                         text=True, timeout=10)
    return run.stdout


def test_teleop_in_tmux_streams_and_quits(service: FakeService, tmux: list[str],
                                          tmp_path: Path) -> None:
    rc_file = tmp_path / "rc"
    shell = (f"{P2DX} teleop --connect {service.endpoint}; echo $? > {rc_file}")
    subprocess.run([*tmux, "new-session", "-d", "-s", "teleop", "-x", "100", "-y", "20",
                    "sh", "-c", shell], check=True, timeout=10)
    assert wait_for(lambda: "p2dx teleop" in _pane(tmux), timeout=30.0), _pane(tmux)
    service.publish("state", service.state())
    subprocess.run([*tmux, "send-keys", "-t", "teleop", "Up", "Up"], check=True, timeout=10)
    assert wait_for(lambda: any(c.v_mm_s == 100.0 for _, c in service.commands()), timeout=10.0)
    assert wait_for(lambda: "+100 mm/s" in _pane(tmux), timeout=5.0), _pane(tmux)
    subprocess.run([*tmux, "send-keys", "-t", "teleop", "q"], check=True, timeout=10)
    assert wait_for(rc_file.exists, timeout=15.0), _pane(tmux)
    assert rc_file.read_text().strip() == "0"
    last = service.commands()[-1][1]
    assert (last.v_mm_s, last.w_deg_s) == (0.0, 0.0)
    count = len(service.commands())
    service.cmd_vel_event.clear()
    assert not service.cmd_vel_event.wait(0.5)  # nothing after the zero
    assert len(service.commands()) == count
