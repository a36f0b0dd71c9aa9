"""MCAP recording of published telemetry (JSON messages, one JSON Schema per topic) and reading
it back; the recorder is a TelemetryFanout sink, so it works with or without Zenoh.

Topics are the key expressions (``p2dx/<robot>/state`` ...), log_time and publish_time are the
record's loop time t in ns. Chunks are small and the file is flushed after every chunk, so a
crash leaves a readable prefix; read_recording() reads such a truncated file up to its last
complete record.
"""

from __future__ import annotations

import json
import struct
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from fusion_runtime.telemetry.schema import SCHEMAS, TelemetryError, key_suffix

__all__ = ["McapRecorder", "read_recording", "read_metadata", "RecordingError"]

_PROFILE = "p2dx"
_LIBRARY = "p2dx-fusion"


class RecordingError(TelemetryError):
    """The recording file cannot be created or read (names the file)."""


class McapRecorder:
    """Sink writing every (key, json bytes, t) to an MCAP file.

    Args:
        path: output file (created or truncated).
        chunk_size: bytes per MCAP chunk; smaller = less lost on a crash.
        compression: "zstd", "lz4" or "none".

    Raises RecordingError if the file cannot be opened. Use as a context manager or call
    close() in a ``finally``; close() writes the summary and footer. Thread-safe.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 32 * 1024,
                 compression: str = "zstd") -> None:
        self.path = Path(path)
        table = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}
        if compression not in table:
            raise RecordingError(f"unknown MCAP compression {compression!r} for {self.path}")
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot create recording {self.path}: {exc}") from exc
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=table[compression])
        self._writer.start(profile=_PROFILE, library=_LIBRARY)
        self._file.flush()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._written_size = self._file.tell()
        self.messages = 0

    def _channel(self, key: str) -> int:
        channel_id = self._channels.get(key)
        if channel_id is None:
            suffix = key_suffix(key)
            schema_id = self._schemas.get(suffix, 0)
            model = SCHEMAS.get(suffix)
            if model is not None and suffix not in self._schemas:
                name = str(model.model_fields["schema_"].default)
                schema_id = self._writer.register_schema(
                    name=name, encoding="jsonschema",
                    data=json.dumps(model.model_json_schema()).encode())
                self._schemas[suffix] = schema_id
            channel_id = self._writer.register_channel(
                topic=key, message_encoding="json", schema_id=schema_id)
            self._channels[key] = channel_id
        return channel_id

    def write(self, key: str, data: bytes, t: float) -> None:
        """Record one sample; t in seconds (loop clock), stored as ns (negative -> 0)."""
        ns = max(0, int(round(t * 1e9)))
        with self._lock:
            if self._closed:
                return
            channel_id = self._channel(key)
            self._writer.add_message(channel_id, log_time=ns, data=data, publish_time=ns,
                                     sequence=self.messages)
            self.messages += 1
            # A chunk reached the file when its position moved: push it to the OS now.
            position = self._file.tell()
            if position != self._written_size:
                self._written_size = position
                self._file.flush()

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Store a named string map in the recording (an MCAP Metadata record), e.g. the run's
        description, so a reader needs nothing but the file."""
        with self._lock:
            if self._closed:
                return
            self._writer.add_metadata(name, dict(data))

    def close(self) -> None:
        """Write the last chunk, summary and footer; close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _records(path: str | Path) -> Iterator[object]:
    """Every MCAP record of the file in order; stops quietly at a crashed writer's torn tail.

    Raises RecordingError if the file cannot be opened or is not MCAP.
    """
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed in finally
    except OSError as exc:
        raise RecordingError(f"cannot open recording {path}: {exc}") from exc
    try:
        records = StreamReader(stream, skip_magic=False).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except InvalidMagic as exc:
                raise RecordingError(f"{path} is not an MCAP file: {exc}") from exc
            except (McapError, struct.error, EOFError):
                return  # truncated tail of a crashed recording
            yield record
    finally:
        stream.close()


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The Metadata records of a recording by name (the last one wins); ``{}`` if none."""
    return {r.name: dict(r.metadata) for r in _records(path) if isinstance(r, Metadata)}


def read_recording(path: str | Path) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """Yield (topic, t seconds, payload dict) of the JSON channels, in file order.

    A file whose writer died (no footer) is read up to its last complete chunk.
    Raises RecordingError if the file cannot be opened or is not MCAP.
    """
    topics: dict[int, str] = {}
    for record in _records(path):
        if isinstance(record, Channel):
            if record.message_encoding == "json":
                topics[record.id] = record.topic
        elif isinstance(record, Message):
            topic = topics.get(record.channel_id)
            if topic is not None:  # Foxglove channels (protobuf) are not telemetry payloads
                yield topic, record.log_time / 1e9, json.loads(record.data)
