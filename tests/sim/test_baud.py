"""`p2dx sim --baud N`: what the pty sends is paced like a serial line (10 bits per byte), on a
real pty and the wall clock. At 9600 baud the 10 Hz SIP cycle still holds."""

import os
import select
import statistics
import time

import pytest

from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.main import build_parser
from fusion_runtime.cli.sim import cmd_sim
from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

# Wire bytes from ARCOS.md (section 2: handshake; command table: OPEN, PULSE).
SYNC0 = bytes.fromhex("FA FB 03 00 00 00")
SYNC1 = bytes.fromhex("FA FB 03 01 00 01")
SYNC2 = bytes.fromhex("FA FB 03 02 00 02")
OPEN = bytes.fromhex("FA FB 03 01 00 01")
PULSE = SYNC0
SIP_IDS = (0x32, 0x33)


class TimedPty:
    """Reads a pty byte by byte-chunk, stamping every byte with its arrival time (monotonic s);
    splits the stream into packets by the ARCOS framing (FA FB, count)."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.buf: list[tuple[float, int]] = []

    def write(self, data: bytes) -> None:
        os.write(self.fd, data)

    def packets(self, seconds: float, on_packet=None):  # type: ignore[no-untyped-def]
        """(first byte time, last byte time, packet bytes) of every packet within seconds."""
        out = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.fd], [], [], max(0.0, deadline - time.monotonic()))
            if not r:
                continue
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                continue
            now = time.monotonic()
            self.buf.extend((now, b) for b in data)
            while True:
                raw = bytes(b for _, b in self.buf)
                start = raw.find(b"\xfa\xfb")
                if start < 0 or len(raw) < start + 3:
                    break
                end = start + 3 + raw[start + 2]
                if len(raw) < end:
                    break
                pkt = (self.buf[start][0], self.buf[end - 1][0], raw[start:end])
                del self.buf[:end]
                out.append(pkt)
                if on_packet is not None:
                    on_packet(pkt)
        return out

    def close(self) -> None:
        os.close(self.fd)


def _open_session(client: TimedPty) -> None:
    for pkt in (SYNC0, SYNC1, SYNC2):
        client.write(pkt)
        assert client.packets(0.3), f"no reply to {pkt.hex(' ')}"
    client.write(OPEN)


def _run(baud: int | None, seconds: float = 2.5) -> list[tuple[float, float, bytes]]:
    opts = ServeOptions(baud=baud)
    with running_emulator(EmulatorSettings(world="office"), opts) as srv:
        client = TimedPty(srv.pty_path)
        try:
            _open_session(client)
            # Answer every SIP with a PULSE, as a client's cycle would.
            pkts = client.packets(seconds, lambda p: client.write(PULSE)
                                  if p[2][3] in SIP_IDS else None)
        finally:
            client.close()
        assert srv.pty is not None and srv.pty.overrun_bytes == 0
    return [p for p in pkts if p[2][3] in SIP_IDS]


def test_9600_baud_paces_bytes_and_keeps_the_10hz_cycle() -> None:
    byte_s = 10 / 9600
    sips = _run(9600)
    assert len(sips) >= 20
    sips = sips[2:]  # the first cycles follow the handshake
    spans = [last - first for first, last, _ in sips]
    sizes = [len(p) for _, _, p in sips]
    # A SIP takes its length in line time from first to last byte. Scheduling on a loaded
    # machine may delay some bytes (then the line catches up), so 60 % of SIPs must be within
    # 15 % below and 10 ms above their line time, and the median within 5 %.
    line = [(size - 1) * byte_s for size in sizes]
    ok = [0.85 * t <= span <= t + 0.01 for span, t in zip(spans, line, strict=True)]
    assert sum(ok) >= 0.6 * len(ok), list(zip(spans, sizes, strict=True))
    ratio = statistics.median(span / t for span, t in zip(spans, line, strict=True))
    assert ratio == pytest.approx(1.0, abs=0.05)
    # The 10 Hz cycle holds: SIPs complete 100 ms apart on average, none late by a cycle.
    gaps = [b[1] - a[1] for a, b in zip(sips, sips[1:], strict=False)]
    assert statistics.mean(gaps) == pytest.approx(0.1, abs=0.005)
    assert max(gaps) < 0.18
    print(f"\n9600 baud: SIP {min(sizes)}-{max(sizes)} bytes, on the line "
          f"{1000 * statistics.median(spans):.1f} ms median (SIP start -> client can reply), "
          f"cycle {1000 * statistics.mean(gaps):.1f} ms mean, {1000 * max(gaps):.1f} ms max")


def test_115200_is_faster_and_unpaced_arrives_at_once() -> None:
    fast = _run(115200, seconds=1.5)[2:]
    plain = _run(None, seconds=1.5)[2:]
    assert fast and plain
    fast_span = statistics.median(last - first for first, last, _ in fast)
    size = statistics.median(len(p) for _, _, p in fast)
    assert fast_span <= (size - 1) * 10 / 115200 + 0.01
    # Without pacing a SIP is written in one go: its bytes arrive together.
    assert statistics.median(last - first for first, last, _ in plain) < 0.002


def test_baud_option_values() -> None:
    ap = build_parser()
    assert ap.parse_args(["sim", "--baud", "9600"]).baud == 9600
    for bad in ("1200", "fast"):
        with pytest.raises(SystemExit):
            ap.parse_args(["sim", "--baud", bad])
    with pytest.raises(UsageError, match="lockstep"):
        cmd_sim(ap.parse_args(["sim", "--baud", "9600", "--lockstep"]))
    with pytest.raises(ValueError, match="baud"):
        ServeOptions(baud=4800)
