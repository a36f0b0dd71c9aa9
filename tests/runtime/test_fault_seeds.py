"""A handful of seeded runs of the fault suite (p2dx_benchmarks/faults.py): the office mission in
lockstep on the batch link (the pty's bytes and fault injection in one process), each ending
with the outcome its fault calls for. On a pty the same seed can end differently on a loaded
machine, because the loop's hold when SIPs are late is on the wall clock; on the batch link a
seed is one run, the one the sweep's figures in docs/reliability.md come from. The long sweep
is the benchmark (`python -m p2dx_benchmarks.faults --seeds 50`), not a test."""

from __future__ import annotations

from pathlib import Path

import pytest

from p2dx_benchmarks.faults import MIXES, OPT_IN_MIXES, Mix, run_one

_MIX = {m.name: m for m in MIXES}


@pytest.mark.parametrize(("mix", "seed"), [
    ("corrupt", 0), ("corrupt", 1), ("corrupt", 2),  # the three seeds
    # Seeds that ended no_progress in a dead-end room while held sonar readings were
    # forgotten after 1 s (docs/reliability.md, "The fault suite").
    ("corrupt", 51), ("corrupt", 74), ("corrupt", 88),
    # Seeds that a held reading dragged round with the robot as it turned (R3 saw the box at
    # the corridor's east end, or the one at x = 3.2 m, stay in its path and turned the robot
    # away from the goal) before a held reading was dropped past the beam's half-angle.
    ("corrupt", 6), ("corrupt", 38), ("corrupt", 42), ("corrupt", 47), ("corrupt", 117),
    ("corrupt", 145),
    # The seed whose robot ended against the wall at y = 1 m facing away from the goal, its
    # controllers turning it back and forth: the no-progress recovery turn gets it out.
    ("corrupt", 48),
    # The seed whose fused turn on the spot swept the body's front-right corner into the door
    # corner at (11 m, 1 m) and stalled its wheels: the turn guard turns it the other way.
    ("corrupt", 504),
    # A seed whose tight fused turn (80 deg/s at 120-150 mm/s, near x = 2.4 m, y = 0.7 m)
    # sweeps the body into an obstacle without the guard (the next test).
    ("corrupt", 1295),
    ("close_reopen", 4), ("motors_wait", 5), ("jam_backoff", 6),
])
def test_seeded_fault_run_ends_as_the_fault_calls_for(tmp_path: Path, mix: str, seed: int) -> None:
    r = run_one(_MIX[mix], seed, tmp_path, link="batch", files=False)
    assert r.expected, (r.outcome, r.message)
    assert r.outcome == "goal" and r.collisions == 0
    assert r.elapsed_s < 120.0


def test_a_connect_that_fails_under_a_harsh_link_is_an_outcome_not_a_crash(tmp_path: Path) -> None:
    # seed 8 of the opt-in 2 %/10 % mix loses its connect (the first of seeds 0-36 that do:
    # 8, 20, 36; it was seed 28 before the connect kept to one PULSE per SIP, which shifted
    # every later draw of the fault injector)
    harsh = {m.name: m for m in OPT_IN_MIXES}["harsh"]
    r = run_one(harsh, 8, tmp_path, link="batch", files=False)
    assert r.outcome == "connect_failed" and r.expected
    assert "no connection within" in r.message


def test_without_the_turn_guard_seed_1295_sweeps_into_an_obstacle(tmp_path: Path) -> None:
    # the same seed with loop.turn_guard = false: what the guard is there for. (Seed 504 did
    # so, into the door corner, until the connect kept to one PULSE per SIP, which shifted
    # every later draw of the fault injector; 1295 is the only one of seeds 500-1295 that stalls
    # without the guard and reaches the goal with it.)
    mix = {m.name: m for m in OPT_IN_MIXES}["corrupt_no_guard"]
    r = run_one(mix, 1295, tmp_path, link="batch", files=False)
    assert r.outcome == "stalled" and r.collisions == 1


def test_on_the_harsh_link_commands_sent_twice_keep_seed_67_off_the_walls(tmp_path: Path) -> None:
    # 2 % of the bytes flipped both ways: about one 9-byte VEL or RVEL packet in six is lost
    # on its way, and the robot drives on with the one before. Sent once a cycle, seed 67
    # touches a wall and needs 138 s; sent twice while SIPs go missing
    # (loop.command_copies_on_loss = 2), it reaches the goal without touching, in about half
    # that.
    harsh = {m.name: m for m in OPT_IN_MIXES}["harsh"]
    twice = run_one(harsh, 67, tmp_path, link="batch", files=False)
    assert twice.outcome == "goal" and twice.collisions == 0
    once = Mix("harsh_once", harsh.faults, {"command_copies_on_loss": 1}, harsh.expect)
    r = run_one(once, 67, tmp_path, link="batch", files=False)
    assert r.collisions > 0
    assert twice.elapsed_s < r.elapsed_s
