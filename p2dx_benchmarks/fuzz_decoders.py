"""Decoder fuzz harness (`python -m p2dx_benchmarks.fuzz_decoders --frames N`): random and mutated
ARCOS frames in random chunks into both sides — host (FrameDecoder + decode_server_packet) and
device (FrameDecoder + decode_command, and a whole ArcosDevice inside an Emulator).

Theory: after every corrupted frame a quiet gap (``GUARD`` zero bytes, longer than any frame, so
a bogus header inside the corruption cannot reach past it) and a known valid sentinel frame are
inserted; every sentinel must come out, exactly once. No exception may escape; decoder counters
must equal the events seen; the emulator must still complete SYNC0/1/2 afterwards.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from p2dx_bridge.commands import Command, decode_command, encode_command, encode_str_command
from p2dx_bridge.framing import MAX_COUNT, BadFrame, Frame, FrameDecoder, encode_frame
from p2dx_bridge.packets import decode_server_packet
from p2dx_bridge.sip import SIP_STOPPED, Sip, SonarReading, encode_sip
from p2dx_bridge.sync import Sync2Reply
from sim_device.emulator import Emulator, EmulatorSettings

__all__ = ["FuzzOptions", "FuzzReport", "FuzzFailure", "MUTATIONS", "run_fuzz", "handshake", "main"]

GUARD = bytes(MAX_COUNT + 3)  # zeros: no FA, longer than the longest acceptable frame


class FuzzFailure(Exception):
    """A fuzz invariant did not hold; the message says which and with what numbers."""


@dataclass(frozen=True, slots=True)
class FuzzOptions:
    """Frames per side, fraction corrupted, chunk sizes (bytes), batch size, seed."""

    frames: int = 1_000_000
    corrupt_prob: float = 0.3
    chunk_bytes: tuple[int, int] = (1, 300)
    batch: int = 5000
    seed: int = 1
    device: bool = True  # also feed the device stream through a whole ArcosDevice


@dataclass(slots=True)
class FuzzReport:
    """Counts of one side: frames generated, corrupted, decoder events, sentinels."""

    side: str
    frames: int = 0
    corrupted: int = 0
    clean: int = 0
    valid_frames: int = 0
    bad_frames: int = 0
    clean_recovered: int = 0
    sentinels: int = 0
    sentinels_recovered: int = 0
    decoded_packets: int = 0
    bytes_fed: int = 0
    seconds: float = 0.0

    def line(self) -> str:
        """One human-readable summary line."""
        return (f"{self.side}: frames {self.frames} (corrupted {self.corrupted}), valid frames "
                f"{self.valid_frames}, bad frames {self.bad_frames}, sentinels "
                f"{self.sentinels_recovered}/{self.sentinels}, clean {self.clean_recovered}/"
                f"{self.clean}, {self.bytes_fed / 1e6:.1f} MB in {self.seconds:.1f} s")


def _rand_bytes(rng: random.Random, n: int) -> bytes:
    # Bias towards header bytes so bogus headers are common.
    return bytes(rng.choice((0xFA, 0xFB, rng.randrange(256))) for _ in range(n))


def _bit_flip(rng: random.Random, wire: bytes) -> bytes:
    b = bytearray(wire)
    for _ in range(rng.randint(1, 3)):
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    return bytes(b)


def _truncate(rng: random.Random, wire: bytes) -> bytes:
    return wire[: rng.randint(1, len(wire) - 1)]


def _insert(rng: random.Random, wire: bytes) -> bytes:
    at = rng.randint(3, len(wire) - 1)
    return wire[:at] + _rand_bytes(rng, rng.randint(1, 20)) + wire[at:]


def _wrong_count(rng: random.Random, wire: bytes) -> bytes:
    count = (wire[2] + rng.randint(1, 255)) & 0xFF
    return wire[:2] + bytes((count,)) + wire[3:]


def _garbage(rng: random.Random, wire: bytes) -> bytes:
    return _rand_bytes(rng, rng.randint(1, 64))


#: mutation name -> function(rng, valid wire) -> corrupted bytes
MUTATIONS: dict[str, Callable[[random.Random, bytes], bytes]] = {
    "bit_flip": _bit_flip,
    "truncate": _truncate,
    "insert": _insert,
    "wrong_count": _wrong_count,
    "garbage": _garbage,
}


def _host_pool(rng: random.Random) -> list[bytes]:
    pool: list[bytes] = [encode_frame(0), encode_frame(1),
                         Sync2Reply("p2dx-sim", "Pioneer", "p2dx").encode()]
    for k in range(200):
        n = k % 17
        pool.append(encode_sip(Sip(
            packet_type=0x32 + (k & 1), xpos=rng.randrange(65536), ypos=rng.randrange(65536),
            thpos=rng.randint(-2048, 2047), lvel=rng.randint(-500, 500),
            rvel=rng.randint(-500, 500), battery=rng.randint(100, 140), stall=0, control=0,
            flags=0x1F, compass=0,
            sonar=tuple(SonarReading(rng.randrange(16), rng.randrange(65536)) for _ in range(n)),
            grip_state=0, anport=0, analog=0, digin=0, digout=0,
        )))
    for _ in range(50):
        pool.append(encode_frame(rng.randrange(256), _rand_bytes(rng, rng.randint(0, 60))))
    return list(dict.fromkeys(pool))


def _device_pool(rng: random.Random) -> list[bytes]:
    pool = [encode_command(c) for c in (0, 1, 2, Command.STOP, Command.SETO)]
    for _ in range(200):
        cmd = rng.choice((Command.VEL, Command.RVEL, Command.HEAD, Command.ENABLE, Command.SETV,
                          Command.SETA, Command.SETRA, Command.SONAR, Command.CONFIG,
                          Command.MOVE, Command.DHEAD, Command.VEL2, Command.DIGOUT))
        pool.append(encode_command(cmd, rng.randint(-3000, 3000)))
    for _ in range(50):
        pool.append(encode_frame(rng.randrange(256), _rand_bytes(rng, rng.randint(0, 40))))
    pool.append(encode_str_command(Command.SAY, bytes(rng.randrange(256) for _ in range(10))))
    return list(dict.fromkeys(pool))


HOST_SENTINEL = encode_sip(Sip(
    packet_type=SIP_STOPPED, xpos=0xBEEF, ypos=0xCAFE, thpos=1234, lvel=77, rvel=-77, battery=123,
    stall=0, control=0, flags=0x1F, compass=0, sonar=(SonarReading(3, 4321),), grip_state=0,
    anport=0, analog=0, digin=0, digout=0,
))
DEVICE_SENTINEL = encode_str_command(Command.LCDWRITE, b"p2dx-fuzz-sentinel")


def _side(name: str, pool: list[bytes], sentinel: bytes, opts: FuzzOptions,
          decode: Callable[[Frame, random.Random], object],
          also: Callable[[bytes], None] | None) -> FuzzReport:
    rng = random.Random(f"{opts.seed}-{name}")
    rep = FuzzReport(name)
    dec = FrameDecoder()
    mutations = list(MUTATIONS.values())
    pool_set = frozenset(pool)
    events_frames = events_bad = 0
    t0 = time.perf_counter()
    left = opts.frames
    while left > 0:
        n = min(left, opts.batch)
        left -= n
        parts: list[bytes] = []
        for _ in range(n):
            wire = rng.choice(pool)
            if rng.random() < opts.corrupt_prob:
                parts.append(rng.choice(mutations)(rng, wire))
                parts.append(GUARD)
                parts.append(sentinel)
                rep.corrupted += 1
                rep.sentinels += 1
            else:
                parts.append(wire)
                rep.clean += 1
        if left == 0:
            parts.append(GUARD)  # flush anything still pending at the end of the stream
        data = b"".join(parts)
        rep.frames += n
        rep.bytes_fed += len(data)
        i = 0
        lo, hi = opts.chunk_bytes
        while i < len(data):
            step = rng.randint(lo, hi)
            chunk = data[i : i + step]
            i += step
            if also is not None:
                also(chunk)
            for ev in dec.feed(chunk):
                if type(ev) is Frame:
                    events_frames += 1
                    wire = ev.wire
                    if wire == sentinel:
                        rep.sentinels_recovered += 1
                    elif wire in pool_set:
                        rep.clean_recovered += 1
                    decode(ev, rng)
                    rep.decoded_packets += 1
                elif type(ev) is BadFrame:
                    events_bad += 1
    rep.seconds = time.perf_counter() - t0
    rep.valid_frames = events_frames
    rep.bad_frames = events_bad
    problems = []
    if dec.frames != events_frames:
        problems.append(f"decoder.frames {dec.frames} != Frame events {events_frames}")
    if dec.bad_checksum + dec.bad_count != events_bad:
        problems.append(f"decoder bad counters {dec.bad_checksum}+{dec.bad_count} != "
                        f"BadFrame events {events_bad}")
    if rep.sentinels_recovered != rep.sentinels:
        problems.append(f"sentinels {rep.sentinels_recovered} of {rep.sentinels} recovered")
    if rep.clean_recovered < rep.clean:
        problems.append(f"clean frames {rep.clean_recovered} of {rep.clean} recovered")
    if dec.pending:
        problems.append(f"{dec.pending} bytes still pending after the final guard")
    if problems:
        raise FuzzFailure(f"{name}: " + "; ".join(problems))
    return rep


def handshake(emu: Emulator, attempts: int = 5) -> int:
    """Drive the device through SYNC0/1/2 like a client; the attempt that succeeded (1-based).

    Each attempt first sends a quiet gap, OPEN and CLOSE (bare) to leave any half-open
    session. Raises FuzzFailure when no attempt gets SYNC0, SYNC1 echoes and a SYNC2 reply.
    """
    dev = emu.device
    for attempt in range(1, attempts + 1):
        dev.receive(GUARD + encode_command(1) + encode_command(2), emu.t)
        dev.take_output()
        ok = True
        for sync in (0, 1, 2):
            dev.receive(encode_command(sync), emu.t)
            got = FrameDecoder().feed(dev.take_output())
            ids = [ev.packet_id for ev in got if type(ev) is Frame]
            if ids != [sync]:
                ok = False
                break
        if ok:
            return attempt
    raise FuzzFailure(f"emulator did not complete SYNC0/1/2 in {attempts} attempts")


def run_fuzz(opts: FuzzOptions) -> tuple[FuzzReport, FuzzReport, int]:
    """Fuzz the host side and the device side; (host report, device report, handshake attempt).

    Raises FuzzFailure on a broken invariant; any other exception is a decoder bug escaping.
    """
    rng = random.Random(opts.seed)

    def host_decode(frame: Frame, r: random.Random) -> object:
        return decode_server_packet(frame, handshake=r.random() < 0.5)

    host = _side("host", _host_pool(rng), HOST_SENTINEL, opts, host_decode, None)
    emu = Emulator(EmulatorSettings(world="open_room", seed=opts.seed))

    def device_feed(chunk: bytes) -> None:
        emu.device.receive(chunk, emu.t)
        emu.device.take_output()

    def device_decode(frame: Frame, r: random.Random) -> object:
        return decode_command(frame)

    device = _side("device", _device_pool(rng), DEVICE_SENTINEL, opts, device_decode,
                   device_feed if opts.device else None)
    if opts.device:
        dd = emu.device.decoder
        if dd.frames != device.valid_frames or dd.bad_checksum + dd.bad_count != device.bad_frames:
            raise FuzzFailure(
                f"ArcosDevice decoder saw {dd.frames} frames / {dd.bad_checksum + dd.bad_count} "
                f"bad, the reference {device.valid_frames} / {device.bad_frames}")
    attempt = handshake(emu)
    return host, device, attempt


def main(argv: list[str] | None = None) -> int:
    """CLI: prints one line per side and the handshake result; exit 1 on a failure."""
    ap = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.fuzz_decoders")
    ap.add_argument("--frames", type=int, default=1_000_000, help="frames per side")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--corrupt", type=float, default=0.3, help="fraction of frames corrupted")
    ap.add_argument("--no-device", action="store_true", help="skip the whole-ArcosDevice feed")
    args = ap.parse_args(argv)
    opts = FuzzOptions(frames=args.frames, corrupt_prob=args.corrupt, seed=args.seed,
                       device=not args.no_device)
    t0 = time.perf_counter()
    try:
        host, device, attempt = run_fuzz(opts)
    except FuzzFailure as exc:
        print(f"fuzz FAILED: {exc}", file=sys.stderr)
        return 1
    print(host.line())
    print(device.line())
    print(f"emulator handshake after fuzzing: ok (attempt {attempt})")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
