"""Supervisor rules on scripted energy sequences (order: corridor, goal, avoid, wall)."""

from __future__ import annotations

import pytest

from fusion_runtime.config import CONTROLLER_NAMES, SupervisorConfig
from fusion_runtime.fusion.supervisor import Supervisor, SupervisorDecision

CFG = SupervisorConfig(abrupt_delta=0.5, growth_eps=1e-3, gradual_cycles=5, lowpass_alpha=0.3)
ALL = (True, True, True, True)


def run(sup: Supervisor, rows: list[tuple[float, float, float, float]],
        ctx: tuple[bool, ...] = ALL) -> list[SupervisorDecision]:
    return [sup.update(r, ctx) for r in rows]


def test_first_cycle_only_records() -> None:
    d = Supervisor(CFG, CONTROLLER_NAMES).update((5.0, 9.0, 3.0, 2.0), ALL)
    assert (d.phase, d.phase_changed, d.eliminated, d.reasons) == (0, False, frozenset(), ())
    assert d.total_energy == 19.0


def test_abrupt_growth_starts_a_phase_and_clears_eliminations() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0 - 0.01 * k, 5.0 - 0.001 * k, 0.5, 0.2 + 0.05 * k) for k in range(8)]
    ds = run(sup, rows)
    assert "wall" in ds[-1].eliminated
    d = sup.update((1.0 + 0.6, 5.0 - 0.008, 0.5, 0.2 + 0.4), ALL)  # corridor jumps by 0.6+
    assert (d.phase, d.phase_changed) == (1, True)
    assert d.reasons == ("abrupt:corridor",)
    assert d.eliminated == frozenset()
    d = sup.update((1.6, 4.99, 0.5, 0.6), ALL)
    assert (d.phase, d.phase_changed) == (1, False)


def test_gradual_total_and_controller_growth_eliminates_it() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0 - 0.01 * k, 5.0 - 0.001 * k, 0.5, 0.2 + 0.05 * k) for k in range(12)]
    ds = run(sup, rows)
    assert all(d.eliminated == frozenset() for d in ds[:5])
    assert ds[5].eliminated == frozenset({"wall"})
    assert ds[5].reasons == ("gradual:wall",)
    assert all(d.eliminated == frozenset({"wall"}) and d.reasons == () for d in ds[6:])
    assert all(d.phase == 0 for d in ds)
    assert ds[6].total_energy == pytest.approx(rows[6][0] + rows[6][1] + rows[6][2])


def test_no_elimination_when_total_decreases() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0, 5.0 - 0.1 * k, 0.5, 0.2 + 0.05 * k) for k in range(20)]
    assert all(d.eliminated == frozenset() for d in run(sup, rows))


def test_goal_is_never_eliminated() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0, 5.0 + 0.05 * k, 0.5, 0.2) for k in range(20)]
    ds = run(sup, rows)
    assert all(d.eliminated == frozenset() for d in ds)
    assert all(d.phase == 0 for d in ds)


def test_out_of_context_is_eliminated_each_cycle_only() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    d0 = sup.update((0.0, 5.0, 0.0, 0.0), (False, True, False, False))
    assert d0.eliminated == frozenset({"corridor", "avoid", "wall"})
    assert d0.reasons == ("out_of_context:corridor", "out_of_context:avoid", "out_of_context:wall")
    assert d0.total_energy == 5.0
    d1 = sup.update((0.0, 4.9, 0.0, 0.3), (False, True, False, True))
    assert d1.eliminated == frozenset({"corridor", "avoid"})
    assert not d1.phase_changed  # entering with 0.3 < abrupt_delta
    d2 = sup.update((0.0, 4.8, 2.0, 0.29), (False, True, True, True))
    assert d2.phase_changed and d2.phase == 1  # avoid appears with V = 2: new objective
    assert d2.reasons == ("abrupt:avoid", "out_of_context:corridor")


def test_noise_within_the_window_does_not_trigger() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0, 5.0, 0.5, 0.2 + (0.02 if k % 2 else 0.0)) for k in range(60)]
    ds = run(sup, rows)
    assert all(d.eliminated == frozenset() and not d.phase_changed for d in ds)


def test_growth_must_be_sustained_for_n_cycles() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    # 4 cycles of growth, then flat: count never reaches 5
    rows = [(1.0, 5.0, 0.5, 0.2 + 0.05 * min(k, 4)) for k in range(6)]
    rows += [(1.0, 5.0, 0.5, 0.4 - 0.05 * k) for k in range(10)]
    assert all(d.eliminated == frozenset() for d in run(sup, rows))


def test_relative_mode() -> None:
    cfg = SupervisorConfig(abrupt_mode="relative", abrupt_ratio=0.5, growth_eps=1e-3)
    sup = Supervisor(cfg, CONTROLLER_NAMES)
    sup.update((1.0, 5.0, 0.5, 0.2), ALL)
    d = sup.update((1.0, 5.0, 0.5, 0.29), ALL)  # +0.09 < 0.5*0.2
    assert not d.phase_changed
    d = sup.update((1.0, 5.0, 0.5, 0.5), ALL)  # +0.21 > 0.5*0.29
    assert d.phase_changed and d.reasons == ("abrupt:wall",)


def test_reset() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    sup.update((1.0, 5.0, 0.5, 0.2), ALL)
    sup.update((1.0, 5.0, 0.5, 2.2), ALL)
    assert sup.phase == 1
    sup.reset()
    assert sup.phase == 0
    d = sup.update((1.0, 5.0, 0.5, 9.2), ALL)
    assert not d.phase_changed


def test_new_phase_restarts_cleanly_for_the_next_waypoint() -> None:
    sup = Supervisor(CFG, CONTROLLER_NAMES)
    rows = [(1.0 - 0.01 * k, 5.0 - 0.001 * k, 0.5, 0.2 + 0.05 * k) for k in range(8)]
    assert "wall" in run(sup, rows)[-1].eliminated
    sup.new_phase()
    # the goal energy jumps (a farther objective): recorded, not taken for abrupt growth
    d = sup.update((1.0, 9.0, 0.5, 0.6), ALL)
    assert (d.phase, d.phase_changed, d.eliminated) == (1, True, frozenset())
    assert d.reasons == ("new_phase",)
    d = sup.update((1.0, 8.99, 0.5, 0.6), ALL)
    assert (d.phase, d.phase_changed, d.reasons) == (1, False, ())
    # growth is counted afresh: five more cycles of wall growth before it goes again
    ds = run(sup, [(1.0, 8.9 - 0.01 * k, 0.5, 0.65 + 0.05 * k) for k in range(6)])
    assert all("wall" not in x.eliminated for x in ds[:4])
    assert "wall" in ds[-1].eliminated
