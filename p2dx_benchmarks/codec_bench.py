"""The ARCOS codec — SIPs decoded per second (``FrameDecoder.feed`` +
``decode_sip`` on a chunked stream of SIPs with 5 sonar readings) and commands encoded per
second (VEL/RVEL with varying arguments)."""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from typing import Any

from p2dx_benchmarks.stats import summarize
from p2dx_bridge.commands import Command, encode_command
from p2dx_bridge.framing import Frame, FrameDecoder
from p2dx_bridge.sip import SIP_MOVING, Sip, SonarReading, decode_sip, encode_sip

__all__ = ["CodecBenchOptions", "realistic_sips", "sip_stream", "run_codec_bench"]


@dataclass(frozen=True, slots=True)
class CodecBenchOptions:
    """Rounds; SIPs and commands per round; read chunk sizes (bytes) of the stream."""

    rounds: int = 10
    sips: int = 5000
    commands: int = 20000
    sonar_per_sip: int = 5
    chunk_bytes: tuple[int, int] = (16, 512)
    seed: int = 3


def realistic_sips(n: int, sonar_per_sip: int, rng: random.Random) -> list[Sip]:
    """``n`` SIPs of a moving robot (raw units) with ``sonar_per_sip`` readings each, the discs
    walking through the 16-disc firing order as on the real robot."""
    sips: list[Sip] = []
    for k in range(n):
        readings = tuple(
            SonarReading((k * sonar_per_sip + j) % 16, rng.randint(300, 18000))
            for j in range(sonar_per_sip)
        )
        sips.append(Sip(
            packet_type=SIP_MOVING, xpos=(1000 + 30 * k) & 0xFFFF, ypos=(2000 + 7 * k) & 0xFFFF,
            thpos=(k * 3) % 2048, lvel=rng.randint(250, 320), rvel=rng.randint(250, 320),
            battery=130, stall=0, control=0, flags=0x001F, compass=0, sonar=readings,
            grip_state=0, anport=0, analog=0, digin=0, digout=0, battery_x10=1300,
            rotvel=rng.randint(-200, 200),
        ))
    return sips


def sip_stream(sips: list[Sip]) -> bytes:
    """The wire bytes of every SIP back to back."""
    return b"".join(encode_sip(s) for s in sips)


def _chunks(data: bytes, rng: random.Random, sizes: tuple[int, int]) -> list[bytes]:
    out: list[bytes] = []
    i = 0
    while i < len(data):
        n = rng.randint(*sizes)
        out.append(data[i : i + n])
        i += n
    return out


def run_codec_bench(opts: CodecBenchOptions) -> dict[str, Any]:
    """SIPs decoded per second and commands encoded per second, per-round rates summarised.

    Raises RuntimeError if the decoder does not return exactly the SIPs that were encoded.
    """
    rng = random.Random(opts.seed)
    sips = realistic_sips(opts.sips, opts.sonar_per_sip, rng)
    chunks = _chunks(sip_stream(sips), rng, opts.chunk_bytes)
    values = [(rng.randint(-300, 300), rng.randint(-90, 90)) for _ in range(opts.commands // 2)]
    vel, rvel = Command.VEL, Command.RVEL
    sip_rates: list[float] = []
    cmd_rates: list[float] = []
    for _ in range(opts.rounds):
        dec = FrameDecoder()
        decoded = 0
        t0 = time.perf_counter_ns()
        for chunk in chunks:
            for ev in dec.feed(chunk):
                if type(ev) is Frame:
                    decode_sip(ev)
                    decoded += 1
        dt = (time.perf_counter_ns() - t0) / 1e9
        if decoded != opts.sips or dec.bad_checksum or dec.bad_count:
            raise RuntimeError(f"codec bench decoded {decoded} of {opts.sips} SIPs")
        sip_rates.append(decoded / dt)
        t0 = time.perf_counter_ns()
        for v, w in values:
            encode_command(vel, v)
            encode_command(rvel, w)
        dt = (time.perf_counter_ns() - t0) / 1e9
        cmd_rates.append(2 * len(values) / dt)
    return {
        "sips_per_s": summarize(sip_rates, "SIP/s").as_dict(),
        "commands_per_s": summarize(cmd_rates, "cmd/s").as_dict(),
        "sip_bytes": len(encode_sip(sips[0])),
        "sonar_per_sip": opts.sonar_per_sip,
        "targets": {"sips_per_s": 100000.0},
    }
