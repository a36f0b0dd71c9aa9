"""The collector pacer: no automatic collection during a mission, due collections at tick()."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from fusion_runtime.gc_pacer import CollectorPacer


@pytest.fixture
def collector_state() -> Iterator[None]:
    """Leave the interpreter's collector as it was found, whatever the test did."""
    enabled, threshold = gc.isenabled(), gc.get_threshold()
    yield
    gc.set_threshold(*threshold)
    gc.unfreeze()
    (gc.enable if enabled else gc.disable)()


def _cycles(n: int) -> list[list[object]]:
    """``n`` reference cycles (objects only the cyclic collector can free)."""
    out = []
    for _ in range(n):
        a: list[object] = []
        a.append(a)
        out.append(a)
    return out


def test_start_stops_automatic_collection_and_stop_restores_it(collector_state: None) -> None:
    gc.enable()
    pacer = CollectorPacer()
    pacer.start()
    assert not gc.isenabled()
    pacer.stop()
    assert gc.isenabled()


def test_stop_leaves_a_disabled_collector_disabled(collector_state: None) -> None:
    gc.disable()
    pacer = CollectorPacer()
    pacer.start()
    pacer.stop()
    assert not gc.isenabled()


def test_tick_runs_the_generations_on_cpythons_schedule(collector_state: None) -> None:
    gc.enable()
    gc.set_threshold(50, 3, 2)
    pacer = CollectorPacer()
    pacer.start()
    pacer.tick()  # nothing allocated since start: nothing is due
    assert pacer.collections == [0, 0, 0]
    alive = []
    for _ in range(6):
        alive.append(_cycles(120))  # twice threshold0 new container objects, kept alive
        pacer.tick()
    # young every tick; the middle one every 3rd young; full after 2 middle ones
    assert pacer.collections == [4, 1, 1]
    pacer.stop()


def test_tick_frees_garbage_that_automatic_collection_would_have(collector_state: None) -> None:
    gc.enable()
    gc.set_threshold(100, 10, 10)
    pacer = CollectorPacer()
    pacer.start()
    _cycles(500)  # unreachable at once
    assert gc.get_count()[0] >= 100  # still pending: the automatic collector is off
    pacer.tick()
    assert gc.get_count()[0] < 100
    pacer.stop()


def test_stop_unfreezes_what_start_froze(collector_state: None) -> None:
    gc.unfreeze()
    garbage = _cycles(50)  # exists before the mission starts: frozen with the setup objects
    pacer = CollectorPacer()
    pacer.start()
    assert gc.get_freeze_count() >= 50
    pacer.stop()
    assert gc.get_freeze_count() == 0
    del garbage
