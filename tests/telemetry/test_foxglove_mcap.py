"""`p2dx demo --record FILE.mcap` with the viz extra: Foxglove channels beside the JSON ones,
read back with the mcap reader; `p2dx report FILE.mcap` still rebuilds the run folder. And the
view without the SDK: a clear exit 2 naming the extra, JSON-only recordings."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fusion_runtime.report.jsonl import read_jsonl
from p2dx_maps.occupancy_file import read_occupancy

pytest.importorskip("foxglove")

FOXGLOVE_CHANNELS = {
    "/map": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
    "/pose": "foxglove.PoseInFrame", "/path": "foxglove.PosesInFrame",
    "/sonar": "foxglove.PointCloud", "/goal": "foxglove.PoseInFrame",
    "/truth/pose": "foxglove.PoseInFrame", "/truth/path": "foxglove.PosesInFrame",
    "/grid": "foxglove.Grid",
}


def _p2dx(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fusion_runtime.cli", *args],
                          capture_output=True, text=True, timeout=180, **kw)  # type: ignore[call-overload]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("rec")
    rec, run = tmp / "run.mcap", tmp / "run"
    res = _p2dx("demo", "--quiet", "--no-telemetry", "--out", str(run), "--record", str(rec))
    assert res.returncode == 0, res.stderr
    return rec, run


def _summary(path: Path) -> tuple[dict[str, str], dict[str, str], Counter[str]]:
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schema = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        encoding = {c.topic: c.message_encoding for c in summary.channels.values()}
        counts = Counter({summary.channels[cid].topic: n
                          for cid, n in summary.statistics.channel_message_counts.items()})
        # the summary agrees with the messages actually in the file
        seen = Counter(ch.topic for _s, ch, _m in reader.iter_messages())
    assert seen == counts
    return schema, encoding, counts


def test_foxglove_and_json_channels_with_their_schemas_and_counts(recorded: tuple[Path, Path]) -> None:
    rec, run = recorded
    schema, encoding, counts = _summary(rec)
    for topic, name in FOXGLOVE_CHANNELS.items():
        assert schema[topic] == name
        assert encoding[topic] == "protobuf"
    assert schema["p2dx/p2dx/state"] == "p2dx.state/2" and encoding["p2dx/p2dx/state"] == "json"
    assert schema["p2dx/p2dx/fusion"] == "p2dx.fusion/1"
    states = len(read_jsonl(run / "states.jsonl"))
    cycles = len(read_jsonl(run / "cycles.jsonl"))
    assert counts["/map"] == 1
    for topic in ("/tf", "/pose", "/sonar", "/truth/pose", "p2dx/p2dx/state"):
        assert counts[topic] == states, topic
    for topic in ("/path", "/truth/path"):  # twice a second of the run's 10 Hz
        assert states // 6 <= counts[topic] <= states // 5 + 2, topic
    for topic in ("/fusion/fused", "/fusion/controllers/goal", "p2dx/p2dx/fusion", "/command"):
        assert counts[topic] == cycles, topic
    assert 1 <= counts["/goal"] <= cycles
    # the sonar grid once a second of the 55.7 s mission, and once more at its end
    assert schema["p2dx/p2dx/grid"] == "p2dx.grid/1"
    assert counts["/grid"] == counts["p2dx/p2dx/grid"]
    assert 55 <= counts["/grid"] <= 58


def test_the_run_folders_grid_is_the_last_grid_published(recorded: tuple[Path, Path]) -> None:
    rec, run = recorded
    with rec.open("rb") as fh:
        last = [json.loads(m.data) for _s, _c, m in make_reader(fh).iter_messages(
            topics=["p2dx/p2dx/grid"])][-1]
    cells = np.frombuffer(base64.b64decode(last["cells"]), dtype=np.int8).reshape(
        last["height"], last["width"])
    saved = read_occupancy(run / "grid.yaml")
    assert saved.cells.shape == cells.shape
    assert saved.origin_mm == pytest.approx((last["origin_x_mm"], last["origin_y_mm"]))
    assert saved.resolution_mm == pytest.approx(last["resolution_mm"])
    # the file is trinary: unknown stays unknown, the rest falls on the thresholds
    assert ((saved.cells == -1) == ((cells < 0) | ((cells >= 19.6) & (cells <= 65)))).all()
    assert ((saved.cells == 100) == (cells > 65)).all()
    assert (cells > 65).sum() > 100 and (cells == -1).sum() > 100 and (saved.cells == 0).sum() > 100


def test_report_rebuilds_the_run_folder_from_the_recording(recorded: tuple[Path, Path],
                                                           tmp_path: Path) -> None:
    rec, run = recorded
    res = _p2dx("report", str(rec), "--out", str(tmp_path / "again"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "again" / "report.md").is_file()
    assert len(read_jsonl(tmp_path / "again" / "states.jsonl")) == len(read_jsonl(run / "states.jsonl"))
    live = json.loads((run / "metrics.json").read_text())
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert again["travelled_distance_m"] == pytest.approx(live["travelled_distance_m"])


_NO_SDK = "import sys; sys.modules['foxglove'] = None; from fusion_runtime.cli.main import main; "


def test_foxglove_without_the_sdk_exits_2_naming_the_extra(tmp_path: Path) -> None:
    code = _NO_SDK + f"sys.exit(main(['demo', '--quiet', '--out', {str(tmp_path)!r}, '--foxglove']))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "viz" in res.stderr and "foxglove-sdk" in res.stderr
    assert "Traceback" not in res.stderr


def test_cli_and_missions_import_no_sdk() -> None:
    code = ("import sys; import fusion_runtime.cli.main, fusion_runtime.experiments.office; "
            "print('foxglove' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.stdout.strip() == "False", res.stderr


def test_recording_without_the_sdk_stays_json_only(tmp_path: Path) -> None:
    code = _NO_SDK.replace("from fusion_runtime.cli.main import main; ", "") + (
        "from pathlib import Path; from fusion_runtime.telemetry.foxglove import open_view; "
        f"print(open_view('p2dx', live=None, record=Path({str(tmp_path / 'x.mcap')!r})))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.stdout.strip() == "None", res.stderr


def test_a_busy_port_or_a_bad_address_is_exit_2(tmp_path: Path) -> None:
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = _p2dx("demo", "--quiet", "--no-telemetry", "--out", str(tmp_path / "r"),
                    "--foxglove", str(port))
    assert res.returncode == 2
    assert f"cannot listen on 127.0.0.1:{port}" in res.stderr and "Traceback" not in res.stderr
    res = _p2dx("demo", "--quiet", "--foxglove", "host:port")
    assert res.returncode == 2 and "--foxglove: expected [HOST:]PORT" in res.stderr
