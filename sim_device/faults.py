"""Seeded fault injection for the emulator's link: corrupted bytes, dropped SIPs, stalls,
link closes and controller resets (all times in simulated seconds)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FaultSettings", "FaultInjector", "FaultCounters"]


@dataclass(frozen=True, slots=True)
class FaultSettings:
    """What to break and when; everything off by default."""

    corrupt_rate: float = 0.0  # fraction of bytes flipped, both directions
    drop_rate: float = 0.0  # fraction of SIPs not sent
    stall_ms: float = 0.0  # SIP stream pause length
    stall_every_s: float = 0.0  # period of SIP stream pauses (0 = once at stall_every... off)
    close_after_s: float = 0.0  # close the link this long after a session opened (0 = never)
    reopen_after_s: float = 0.0  # accept again this long after closing (0 = immediately)
    reset_after_s: float = 0.0  # send the 0xFF reset notice this long after OPEN (0 = never)
    # The MOTORS button / an e-stop: motors off this long after OPEN, and ENABLE has no effect
    # until motors_on_at_s (0 = never), when they come back on by themselves (the button).
    motors_off_at_s: float = 0.0
    motors_on_at_s: float = 0.0
    # Wheels jammed for forward motion (pinned against a box below the sonar) from jam_at_s
    # after OPEN for jam_for_s (0 = for good); reversing and turning still work.
    jam_at_s: float = 0.0
    jam_for_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("corrupt_rate", "drop_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within 0..1, got {value}")
        for name in ("stall_ms", "stall_every_s", "close_after_s", "reopen_after_s",
                     "reset_after_s", "motors_off_at_s", "motors_on_at_s", "jam_at_s", "jam_for_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative")
        if self.motors_on_at_s and not self.motors_off_at_s:
            raise ValueError("motors_on_at_s needs motors_off_at_s")
        if self.motors_on_at_s and self.motors_on_at_s <= self.motors_off_at_s:
            raise ValueError("motors_on_at_s must be later than motors_off_at_s")
        if self.jam_for_s and not self.jam_at_s:
            raise ValueError("jam_for_s needs jam_at_s")


@dataclass(slots=True)
class FaultCounters:
    """What was actually injected, for comparison with what the client counted."""

    corrupted_bytes_out: int = 0
    corrupted_bytes_in: int = 0
    corrupted_frames_out: int = 0  # writes (SIPs, replies) with at least one flipped byte
    corrupted_sips: int = 0
    dropped_sips: int = 0
    stalled_sips: int = 0
    closes: int = 0
    resets: int = 0
    motors_off: int = 0  # MOTORS button presses that turned the motors off
    motors_on: int = 0
    jams: int = 0


class FaultInjector:
    """Applies :class:`FaultSettings` with its own seeded generator."""

    def __init__(self, settings: FaultSettings, seed: int) -> None:
        self.settings = settings
        self.rng = np.random.default_rng(seed + 7919)
        self.counters = FaultCounters()
        s = settings
        # the kinds of fault these settings ever inject (a setting of 0 never fires), so that a
        # run without one skips its bookkeeping
        self.corrupts = s.corrupt_rate > 0.0
        self.sip_faults = s.drop_rate > 0.0 or (s.stall_ms > 0 and s.stall_every_s > 0)
        self.link_faults = s.reset_after_s > 0 or s.close_after_s > 0
        self.body_faults = s.motors_off_at_s > 0 or s.motors_on_at_s > 0 or s.jam_at_s > 0

    def corrupt(self, data: bytes, outgoing: bool) -> bytes:
        """Flip each byte with probability ``corrupt_rate`` (XOR with a non-zero mask)."""
        rate = self.settings.corrupt_rate
        if rate <= 0.0 or not data:
            return data
        hits = self.rng.random(len(data)) < rate
        n = int(hits.sum())
        if n == 0:
            return data
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        buf[hits] ^= self.rng.integers(1, 256, size=n, dtype=np.uint8)
        if outgoing:
            self.counters.corrupted_bytes_out += n
            self.counters.corrupted_frames_out += 1
        else:
            self.counters.corrupted_bytes_in += n
        return buf.tobytes()

    def drop_sip(self) -> bool:
        """Whether to suppress this SIP."""
        if self.settings.drop_rate > 0.0 and self.rng.random() < self.settings.drop_rate:
            self.counters.dropped_sips += 1
            return True
        return False

    def stalled(self, session_t: float) -> bool:
        """Whether the SIP stream is paused at ``session_t`` s after OPEN."""
        s = self.settings
        if s.stall_ms <= 0 or s.stall_every_s <= 0:
            return False
        phase = session_t % s.stall_every_s
        start = s.stall_every_s - s.stall_ms / 1000.0
        if session_t >= s.stall_every_s - s.stall_ms / 1000.0 and phase >= start:
            self.counters.stalled_sips += 1
            return True
        return False
