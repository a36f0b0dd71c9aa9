"""MCAP recording: round trip through the fan-out, schemas per topic, crash-truncated files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from fusion_runtime.telemetry.publisher import TelemetryFanout
from fusion_runtime.telemetry.recorder import McapRecorder, RecordingError, read_recording
from fusion_runtime.telemetry.schema import FusionPayload, StatePayload
from tests.support.samples import make_command, make_cycle, make_health, make_state


class ListSink:
    def __init__(self) -> None:
        self.items: list[tuple[str, bytes, float]] = []

    def write(self, key: str, data: bytes, t: float) -> None:
        self.items.append((key, data, t))

    def close(self) -> None:
        pass


def _record_run(path: Path, cycles: int = 20) -> ListSink:
    seen = ListSink()
    fan = TelemetryFanout("p2dx", [McapRecorder(path), seen])
    try:
        for i in range(cycles):
            t = 0.1 * i
            fan.on_state(make_state(t=t))
            fan.on_cycle(make_cycle(cycle=i, t=t))
            fan.on_command(make_command(cycle=i, t=t))
            fan.on_health(make_health(t=t))
    finally:
        fan.close()  # closes the recorder too
    return seen


def test_round_trip_equals_what_was_published(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    seen = _record_run(path)
    back = list(read_recording(path))
    expected = [(k, t, json.loads(d)) for k, d, t in seen.items]
    assert len(back) == 20 * 3 + 2  # health at t = 0.0 and 1.0 only
    assert [(k, round(t, 9), p) for k, t, p in back] == [
        (k, round(t, 9), p) for k, t, p in expected]
    assert back[1][0] == "p2dx/p2dx/fusion" and back[1][2]["cycle"] == 0


def test_topics_schemas_and_times(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _record_run(path, cycles=3)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"p2dx/p2dx/state", "p2dx/p2dx/fusion", "p2dx/p2dx/command",
                               "p2dx/p2dx/health"}
        assert {c.message_encoding for c in topics.values()} == {"json"}
        state_schema = summary.schemas[topics["p2dx/p2dx/state"].schema_id]
        assert state_schema.name == "p2dx.state/2"
        assert state_schema.encoding == "jsonschema"
        assert json.loads(state_schema.data) == StatePayload.model_json_schema()
        fusion_schema = summary.schemas[topics["p2dx/p2dx/fusion"].schema_id]
        assert json.loads(fusion_schema.data) == FusionPayload.model_json_schema()
        times = [m.log_time for _, _, m in reader.iter_messages(topics=["p2dx/p2dx/command"])]
    assert times == [0, 100_000_000, 200_000_000]


def test_crash_leaves_readable_prefix(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    rec = McapRecorder(path, chunk_size=2048)
    try:
        for i in range(200):
            rec.write("p2dx/p2dx/command", json.dumps({"cycle": i}).encode(), i * 0.1)
        crashed = path.read_bytes()  # what is on disk if the process died here
    finally:
        rec.close()
    (tmp_path / "prefix.mcap").write_bytes(crashed[:-3])  # and a torn last write
    back = list(read_recording(tmp_path / "prefix.mcap"))
    assert 50 < len(back) < 200
    assert [p["cycle"] for _, _, p in back] == list(range(len(back)))
    assert len(list(read_recording(path))) == 200


def test_close_is_idempotent_and_late_writes_ignored(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapRecorder(path, compression="none") as rec:
        rec.write("p2dx/p2dx/stop", b"{}", 1.0)
    rec.close()
    rec.write("p2dx/p2dx/stop", b"{}", 2.0)
    assert list(read_recording(path)) == [("p2dx/p2dx/stop", 1.0, {})]


def test_not_mcap_and_unwritable_paths_are_named(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"hello, not an mcap file at all")
    with pytest.raises(RecordingError, match="bogus.mcap"):
        list(read_recording(bogus))
    with pytest.raises(RecordingError, match="missing"):
        list(read_recording(tmp_path / "missing.mcap"))
    with pytest.raises(RecordingError, match="nodir"):
        McapRecorder(tmp_path / "nodir" / "x.mcap")
    with pytest.raises(RecordingError, match="compression 'brotli'"):
        McapRecorder(tmp_path / "y.mcap", compression="brotli")
