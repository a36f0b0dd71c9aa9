"""An option that would do nothing is refused with one line naming it (exit 2)."""

from __future__ import annotations

import pytest

from fusion_runtime.cli.main import main


@pytest.mark.parametrize(("argv", "named"), [
    (["sim", "--stall-ms", "300"], "--stall-ms does nothing without --stall-every"),
    (["sim", "--stall-every", "2"], "--stall-every does nothing without --stall-ms"),
    (["sim", "--reopen-after", "1"], "--reopen-after does nothing without --close-after"),
    (["sim", "--lockstep-timeout", "0.5"], "--lockstep-timeout does nothing without --lockstep"),
    (["demo", "--scenario", "common-objective", "--world", "corridor"], "--world"),
    (["demo", "--scenario", "common-objective", "--goal", "-3,2", "--drop", "0.1"],
     "--goal, --drop: not used by --scenario common-objective"),
    (["demo", "--scenario", "common-objective", "--record", "x.mcap"], "--record"),
])
def test_option_without_effect_is_refused(argv: list[str], named: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert named in err
    assert len(err.strip().splitlines()) == 1
