"""Run report: synthetic run folder -> report.md + PNGs, rebuild equality, Table 3 text."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fusion_runtime.records import ControllerOutput, CycleRecord, StateSample
from fusion_runtime.report.document import (
    format_table3,
    load_map_segments,
    rebuild_report,
    write_report,
)
from fusion_runtime.report.jsonl import read_jsonl, to_jsonable, write_jsonl
from fusion_runtime.report.metrics import (
    INDEX_KEYS,
    compute_metrics,
    ideal_metrics,
    smoothness_of_turn,
)
from fusion_runtime.report.plots import sonar_hit_points

P2DX_SONARS = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
    (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
)
PNGS = ("path.png", "energy.png", "covariances.png", "commands.png")
SEGMENTS = np.array([[-500, -1000, 6000, -1000], [-500, 1000, 6000, 1000]], dtype=float)


def _make_run(run_dir: Path, n: int = 300, truth: bool = True) -> dict:
    run_dir.mkdir(parents=True, exist_ok=True)
    t = np.arange(n) * 0.1
    x = 200.0 * t
    y = 300.0 * np.sin(t / 5.0)
    th = np.arctan2(np.gradient(y), np.gradient(x))
    cycles, states, d_mins = [], [], []
    for i in range(n):
        sonar = [1000.0 - y[i] if k < 8 else 1000.0 + y[i] for k in range(16)]
        sonar[3] = math.inf  # no echo
        sonar[5] = math.nan if i % 2 else sonar[5]  # no fresh reading
        states.append(StateSample(
            t=float(t[i]), x_mm=float(x[i]), y_mm=float(y[i]), th_rad=float(th[i]),
            v_mm_s=200.0, w_deg_s=0.0, left_mm_s=200.0, right_mm_s=200.0, battery_v=12.5,
            stall_left=False, stall_right=False, motors_enabled=True, sonar_mm=tuple(sonar),
        ))
        d_min = float(min(v for v in sonar if math.isfinite(v)))
        d_mins.append(d_min)
        eliminated = ("wall",) if 100 <= i < 150 else ()
        ctrls = tuple(
            ControllerOutput(
                name=name, v_mm_s=200.0 + 10 * k, w_deg_s=float(k - 1), energy=1.0 / (1 + i + k),
                in_context=True,
                covariance_v=math.inf if name in eliminated else 10.0 ** k,
                covariance_w=math.inf if name in eliminated else 10.0 ** k,
                active=name not in eliminated,
            )
            for k, name in enumerate(("corridor", "goal", "avoid", "wall"))
        )
        cycles.append(CycleRecord(
            cycle=i, t=float(t[i]), x_mm=float(x[i]), y_mm=float(y[i]), th_rad=float(th[i]),
            goal_x_mm=12000.0, goal_y_mm=5000.0, d_min_mm=d_min, d_left_mm=1000.0,
            d_right_mm=1000.0, fuzzy_r=(1.0, 10.0, 100.0, 1000.0), controllers=ctrls,
            fused_v_mm_s=205.0, fused_w_deg_s=0.1, total_energy=sum(c.energy for c in ctrls),
            phase=0 if i < 120 else 1, phase_changed=i == 120, eliminated=eliminated,
            compute_s=0.0002 + 1e-6 * (i % 10), late=i == 7,
        ))
    assert write_jsonl(run_dir / "cycles.jsonl", cycles) == n
    write_jsonl(run_dir / "states.jsonl", states)
    if truth:
        write_jsonl(run_dir / "truth.jsonl", (
            {"t": t[i], "x_mm": x[i] + 5, "y_mm": y[i], "th_rad": th[i], "collision": False,
             "stall": False} for i in range(n)))
    m = compute_metrics(t, x, y, th, d_mins)
    metrics = dict(m, goal_reached=False, final_error_m=7.25, collisions=0,
                   ideal=ideal_metrics(17000.0, smoothness_of_turn(90.0, 17000.0 / 300.0), 500.0))
    (run_dir / "metrics.json").write_text(json.dumps(to_jsonable(metrics)))
    run = {"world": "test-corridor", "segments": SEGMENTS.tolist(), "start": [0, 0, 0],
           "goal": [12000, 5000], "seed": 3, "config": {}, "sonar_poses": P2DX_SONARS}
    (run_dir / "run.json").write_text(json.dumps(run))
    return metrics


def test_write_report_creates_all_files(tmp_path):
    metrics = _make_run(tmp_path / "run")
    report = write_report(tmp_path / "run", SEGMENTS)
    assert report == tmp_path / "run" / "report.md"
    for name in PNGS:
        data = (tmp_path / "run" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    text = report.read_text(encoding="utf-8")
    assert text.startswith("# Run report: test-corridor\n")
    for name in PNGS:
        assert f"]({name})" in text
    assert "| Safety | " + f"{metrics['safety_mm']:.0f} mm" + " | 172 mm | 500 mm |" in text
    assert "- goal reached: no" in text
    assert "- final error: 7.250 m" in text
    assert "- collisions: 0" in text
    assert "- cycles: 300 over 29.90 s, mean period 100.0 ms" in text
    assert "- late cycles (missed deadline): 1" in text
    assert "- phase changes: 1" in text and "- at t = 12.0 s" in text
    assert "- wall eliminated in 50 cycles" in text


def test_rebuild_equals_live_report_byte_for_byte(tmp_path):
    _make_run(tmp_path / "run")
    live = write_report(tmp_path / "run", SEGMENTS).read_bytes()
    for name in ("report.md", *PNGS):
        (tmp_path / "run" / name).unlink()
    rebuilt = rebuild_report(tmp_path / "run")
    assert rebuilt.read_bytes() == live
    for name in PNGS:
        assert (tmp_path / "run" / name).exists()


def test_truth_column_present_when_given(tmp_path):
    metrics = _make_run(tmp_path / "run")
    truth = {k: metrics[k] for k in INDEX_KEYS}
    truth["safety_mm"] = 321.0
    metrics["truth"] = truth
    (tmp_path / "run" / "metrics.json").write_text(json.dumps(to_jsonable(metrics)))
    text = write_report(tmp_path / "run", None).read_text(encoding="utf-8")
    assert "| Index | This run | Truth | Paper | Ideal |" in text
    assert "| 321 mm | 172 mm | 500 mm |" in text


def test_format_table3_contains_paper_numbers_aligned():
    m = {"safety_mm": 180.4, "average_velocity_mm_s": 287.6, "smoothness_deg": 0.812,
         "smoothness_cycle_deg": 0.4, "travelled_distance_m": 16.3, "elapsed_time_s": 56.7}
    out = format_table3(m)
    for s in ("172 mm", "293 mm/s", "0.89°", "16.14 m", "55.10 s"):
        assert s in out
    # no ideal given: the Ideal column is "—" everywhere, never the paper's office values
    for line in out.splitlines()[2:]:
        assert line.rstrip().endswith("—"), line
    assert "56.67 s" not in out and "17.00 m" not in out
    for s in ("180 mm", "288 mm/s", "0.81°", "16.30 m", "56.70 s"):
        assert s in out
    lines = out.rstrip("\n").split("\n")
    assert lines[0].split() == ["Index", "This", "run", "Paper", "Ideal"]
    assert len(lines) == 8
    ends = {len(line) for line in lines}
    assert len(ends) == 1  # every column right-aligned to the same width
    safety = next(line for line in lines if line.startswith("Safety"))
    assert safety.split() == ["Safety", "180", "mm", "172", "mm", "—"]


def test_format_table3_no_echo_and_missing():
    m = {"safety_mm": None, "average_velocity_mm_s": 0.0}
    out = format_table3(m)
    assert "no echo" in out
    assert "—" in out


def test_sonar_hit_points_geometry():
    # Robot at (1000, 2000) facing +y; disc 3 (166, 27, 10 deg) reads 500 mm.
    sonar = [None] * 16
    sonar[3] = 500.0
    sonar[4] = 5000.0  # at max range = no echo, skipped
    states = [{"x_mm": 1000.0, "y_mm": 2000.0, "th_rad": math.pi / 2, "sonar_mm": sonar}]
    hits = sonar_hit_points(states, P2DX_SONARS)
    assert hits.shape == (1, 2)
    a = math.radians(100.0)
    expected = (1000.0 - 27.0 + 500.0 * math.cos(a), 2000.0 + 166.0 + 500.0 * math.sin(a))
    np.testing.assert_allclose(hits[0], expected, atol=1e-9)


def test_jsonl_round_trip_encodes_inf_and_nan_as_null(tmp_path):
    rows = [{"a": math.inf, "b": (1.0, math.nan), "c": np.float64(2.5), "d": np.int64(3)}]
    write_jsonl(tmp_path / "x.jsonl", rows)
    assert (tmp_path / "x.jsonl").read_text() == '{"a":null,"b":[1.0,null],"c":2.5,"d":3}\n'
    assert read_jsonl(tmp_path / "x.jsonl") == [{"a": None, "b": [1.0, None], "c": 2.5, "d": 3}]
    (tmp_path / "bad.jsonl").write_text('{"a": 1}\n{oops\n')
    with pytest.raises(ValueError, match=r"bad\.jsonl:2"):
        read_jsonl(tmp_path / "bad.jsonl")
    assert read_jsonl(tmp_path / "missing.jsonl") == []


def test_missing_run_folder_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="cycles.jsonl"):
        rebuild_report(tmp_path / "nope")


def test_map_file_segments_are_used_on_rebuild(tmp_path):
    run_dir = tmp_path / "run"
    _make_run(run_dir, n=50, truth=False)
    (run_dir / "office.map").write_text(
        "2D-Map\nMinPos: 0 0\nLINES\n0 0 1000 0\n1000 0 1000 500\nDATA\n10 10\n")
    segs = load_map_segments(run_dir / "office.map")
    np.testing.assert_array_equal(segs, [[0, 0, 1000, 0], [1000, 0, 1000, 500]])
    run = json.loads((run_dir / "run.json").read_text())
    del run["segments"]
    run["map"] = "office.map"
    (run_dir / "run.json").write_text(json.dumps(run))
    assert rebuild_report(run_dir).exists()
    (run_dir / "bad.map").write_text("LINES\n0 0 x 1\n")
    with pytest.raises(ValueError, match=r"bad\.map:2"):
        load_map_segments(run_dir / "bad.map")


def test_a_truth_file_added_to_a_run_folder_gives_the_truth_column(tmp_path):
    run_dir = tmp_path / "run"
    metrics = _make_run(run_dir, n=100, truth=False)
    del metrics["collisions"]  # as `p2dx run` writes it: it cannot know
    (run_dir / "metrics.json").write_text(json.dumps(to_jsonable(metrics)))
    # as `p2dx sim --truth` writes it: at rest before the connect and after the stop
    rest0 = [{"t": 0.1 * k, "x_mm": 0.0, "y_mm": 0.0, "th_rad": 0.0, "collisions": 0,
              "sonar_min_mm": 900.0} for k in range(30)]
    moving = [{"t": 3.0 + 0.1 * k, "x_mm": 20.0 * k, "y_mm": 0.0, "th_rad": 0.0,
               "collisions": 0 if k < 50 else 1, "sonar_min_mm": 800.0} for k in range(1, 101)]
    rest1 = [dict(moving[-1], t=13.0 + 0.1 * k) for k in range(1, 40)]
    write_jsonl(run_dir / "truth.jsonl", rest0 + moving + rest1)
    rebuild_report(run_dir)
    text = (run_dir / "report.md").read_text()
    assert "| Index | This run | Truth | Paper | Ideal |" in text
    assert "- collisions: 1" in text
    err = math.hypot(12000 - 2000, 5000) / 1000
    assert f"- final error by true pose: {err:.3f} m" in text
    # only the moving span counts: 2.9 .. 13.0 s, not 0 .. 16.9 s
    assert "| Elapsed time | " in text
    row = next(line for line in text.splitlines() if line.startswith("| Elapsed time |"))
    assert row.split("|")[3].strip() == "10.10 s"
