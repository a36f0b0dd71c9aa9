"""The batch link's fingerprint is a function of the bytes alone: the same run gives the same
digest, and one changed byte in the SIPs gives another."""

from __future__ import annotations

import pytest

from p2dx_benchmarks.link_fingerprint import link_fingerprint, main
from sim_device.device import ArcosDevice


def test_the_same_runs_give_the_same_fingerprint() -> None:
    first = link_fingerprint(offices=0, seeds=1, mixes=1)
    assert len(first) == 16 and int(first, 16) >= 0
    assert link_fingerprint(offices=0, seeds=1, mixes=1) == first


def test_a_sip_one_millisecond_later_changes_the_fingerprint(
        monkeypatch: pytest.MonkeyPatch) -> None:
    before = link_fingerprint(offices=0, seeds=1, mixes=1)
    sip = ArcosDevice.sip

    def later(self: ArcosDevice, t_s: float = 0.0) -> bytes:
        return sip(self, t_s + 0.001)  # uC TIME one ms on: two bytes of each SIP differ

    monkeypatch.setattr(ArcosDevice, "sip", later)
    assert link_fingerprint(offices=0, seeds=1, mixes=1) != before


def test_a_negative_count_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--seeds", "-1"])
    assert exc.value.code == 2
    assert "--seeds: must be >= 0" in capsys.readouterr().err
