"""A tiny run of the decoder fuzz harness: no exception escapes, every sentinel is recovered,
counters match, and the emulator still completes its handshake."""

from __future__ import annotations

import random

import pytest

from p2dx_benchmarks.fuzz_decoders import (
    GUARD,
    HOST_SENTINEL,
    MUTATIONS,
    FuzzFailure,
    FuzzOptions,
    handshake,
    main,
    run_fuzz,
)
from p2dx_bridge.framing import FrameDecoder
from sim_device.emulator import Emulator, EmulatorSettings


def test_small_run_recovers_every_sentinel() -> None:
    host, device, attempt = run_fuzz(FuzzOptions(frames=2000, batch=500, seed=3))
    for rep in (host, device):
        assert rep.frames == 2000
        assert rep.corrupted + rep.clean == 2000
        assert rep.corrupted > 400  # ~30 % of 2000
        assert rep.sentinels == rep.corrupted
        assert rep.sentinels_recovered == rep.sentinels
        assert rep.clean_recovered >= rep.clean
        assert rep.bad_frames > 0
    # the quiet gap, OPEN and CLOSE leave whatever the fuzz left half open: CLOSE returns the
    # device to its wait state (ARCOS.md 2.2), so the first attempt's SYNC0/1/2 succeed
    assert attempt == 1


def test_mutations_break_the_frame() -> None:
    rng = random.Random(0)
    for name, mutate in MUTATIONS.items():
        for _ in range(50):
            bad = mutate(rng, HOST_SENTINEL)
            dec = FrameDecoder()
            frames = [ev for ev in dec.feed(bad + GUARD) if type(ev).__name__ == "Frame"]
            assert all(f.wire != HOST_SENTINEL for f in frames), name


def test_handshake_after_open_session() -> None:
    emu = Emulator(EmulatorSettings(world="open_room"))
    assert handshake(emu) == 1
    # Now READY (after SYNC2): the attempt's OPEN opens a session and its CLOSE returns the
    # device to the wait state (ARCOS.md 2.2), so the next handshake succeeds at once too.
    assert handshake(emu) == 1
    assert handshake(emu) == 1


def test_handshake_failure_is_reported() -> None:
    emu = Emulator(EmulatorSettings(world="open_room"))
    emu.device.receive = lambda data, now: None  # type: ignore[method-assign]
    with pytest.raises(FuzzFailure, match="SYNC0/1/2"):
        handshake(emu, attempts=2)


def test_cli_prints_counts(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--frames", "300", "--seed", "9"]) == 0
    out = capsys.readouterr().out
    assert "host: frames 300" in out
    assert "device: frames 300" in out
    assert "handshake after fuzzing: ok" in out
