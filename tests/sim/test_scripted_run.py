"""The emulator's ground truth and SIPs along a fixed command script equal the figures the
emulator produced before the fast geometry (tests/sim/data/scripted_run_before.json, written by
tests/support/scripted_run.py run on the code before that change)."""

import json
from pathlib import Path

import pytest

from tests.support.scripted_run import (
    COLUMNS,
    SCENARIOS,
    Scenario,
    assert_rows_match,
    scripted_rows,
)

BEFORE = json.loads((Path(__file__).with_name("data") / "scripted_run_before.json")
                    .read_text(encoding="utf-8"))


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_truth_rows_and_sips_match_the_emulator_before(scenario: Scenario) -> None:
    assert BEFORE["columns"] == list(COLUMNS)
    want = BEFORE[scenario.name]
    got = scripted_rows(scenario)
    assert_rows_match(got["rows"], want["rows"], rel_tol=1e-9, abs_tol=1e-6)
    assert got["sips"] == want["sips"]
    assert got["sip_sha256"] == want["sip_sha256"]


def test_the_script_exercises_contact_and_stall() -> None:
    office = BEFORE["office"]["rows"]
    col = {c: i for i, c in enumerate(COLUMNS)}
    assert max(r[col["collisions"]] for r in office) > 0
    assert any(r[col["stall"]] for r in office) and not all(r[col["stall"]] for r in office)
