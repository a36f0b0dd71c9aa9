"""The soak benchmark (p2dx_benchmarks/soak.py), briefly: three 60 s sessions of the built-in office
(every fault of a session fires: motors off and on, a jam, the close), a seeded client on
`p2dx serve`; every accepted goal gets its result, and the service neither exits nor fails
its SIGTERM."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from p2dx_benchmarks.soak import Faults, SoakOptions, format_report, main, run_soak

pytestmark = pytest.mark.timeout(120)


def test_a_short_soak_reports_every_figure_and_loses_no_result(tmp_path: Path) -> None:
    report = run_soak(SoakOptions(map="office", sim_hours=0.05, seed=3,
                                  faults=Faults(session_s=60.0), out=tmp_path,
                                  result_timeout_s=30.0))
    for key in ("sim_hours", "wall_s", "faults", "samples", "goals", "service", "emulator",
                "rss_growth_mb_per_h", "threads_flat", "fds_flat"):
        assert key in report
    goals, service = report["goals"], report["service"]
    for key in ("sent", "accepted", "refused", "refused_by_reason", "results_by_outcome",
                "no_result", "teleop_bursts"):
        assert key in goals
    assert report["sim_hours"] >= 0.05
    assert goals["sent"] > 0 and goals["accepted"] > 0
    assert goals["no_result"] == 0
    assert goals["results"] == goals["accepted"]
    assert service["exits_during_run"] == 0 and service["exit_code_at_sigterm"] == 0
    assert report["emulator"]["sessions"] >= 3 and service["reconnects"] >= 2
    assert len(report["samples"]) >= 2
    assert all(s["rss_mb"] > 0 and s["threads"] > 0 and s["fds"] > 0 for s in report["samples"])
    assert (tmp_path / "runs" / "events.jsonl").exists()
    table = format_report(report)
    assert "| sim h | RSS MB | threads | fds |" in table
    assert "goals with no result: 0" in table
    json.dumps(report)  # --json prints it as it is


def test_no_map_is_a_usage_error_naming_the_option(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("P2DX_AMROFFICE_MAP", raising=False)
    with pytest.raises(SystemExit) as exc:
        main(["--sim-hours", "0.01"])
    assert exc.value.code == 2
    assert "--map FILE" in capsys.readouterr().err
