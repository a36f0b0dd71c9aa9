"""An option that would be parsed and then ignored is refused (exit 2, naming it) instead."""

from __future__ import annotations

import pytest

from fusion_runtime.cli.main import main


@pytest.mark.parametrize(("argv", "named"), [
    (["sim", "--no-pty", "--tcp", "127.0.0.1:0", "--link", "/tmp/p2dx-never"], "--link"),
    (["sim", "--no-pty", "--tcp", "127.0.0.1:0", "--baud", "9600"], "--baud"),
    (["run", "--port", "/tmp/p2dx-never", "--goal", "1,0", "--no-telemetry", "--listen",
      "tcp/127.0.0.1:1"], "--listen"),
    (["run", "--port", "/tmp/p2dx-never", "--goal", "1,0", "--no-telemetry",
      "--accept-commands"], "--accept-commands"),
    (["serve", "--port", "/tmp/p2dx-never", "--no-telemetry", "--connect",
      "tcp/127.0.0.1:1"], "--connect"),
    (["report", "/tmp/p2dx-no-run", "--out", "/tmp/p2dx-no-out"], "--out"),
    (["report", "/tmp/p2dx-no-run", "--rosbag2-storage", "sqlite3"], "--rosbag2-storage"),
    (["report", "/tmp/p2dx-no-run", "--rosbag2-namespace", "/r1"], "--rosbag2-namespace"),
    (["bench", "--quick", "--fleet-max", "3"], "--fleet-max"),
])
def test_an_option_that_would_do_nothing_is_refused(argv: list[str], named: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err
