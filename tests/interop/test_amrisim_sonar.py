"""Our sonar against AMRISim's at 24 poses of AMRISim's own AMROffice.map (read from $AMRISIM,
not copied here). The robot is placed with SIM_SET_POSE (224) and its true pose read back
with SIM_STAT (237 -> SIMSTAT 0x62); our reading is computed at that same true pose. With
the ``single`` model >= 90 % of the readings must be within max(150 mm, 15 %) of AMRISim's."""

import json
import math
import os
from pathlib import Path

import pytest

from p2dx_bridge.params import params_for
from p2dx_maps.map_format import load_map
from sim_device.sonar import SonarArray
from tests.support.interop import ArcosTcp, amrisim, amrisim_dir

# (x mm, y mm, th deg): free places of AMROffice.map (>= 0.7 m from any solid, enclosed,
# >= 8 of 16 discs seeing something), drawn once with numpy seed 7 and fixed here.
POSES = [(-7390, 2890, 2), (-3300, -350, -176), (-8310, 1650, -179), (2340, -1880, -84),
         (-9150, 2810, -94), (-340, 520, 135), (-9390, 2460, 113), (-8340, 1550, -115),
         (-550, 620, 166), (-7430, 3080, 57), (-1910, 510, -152), (-8540, 2720, 138),
         (-3190, -2390, -117), (-5010, 8570, 134), (-3000, -2910, 168), (-4780, 7410, 8),
         (-8350, 3040, 90), (-5000, 7800, -43), (-5320, -30, 138), (-9300, 2830, 50),
         (-7550, -2080, 108), (-7060, 8140, 39), (-6750, 8020, 49), (1910, -3320, 34)]
MODEL = "p3dx-nolaser"  # AMRISim has no p2dx; p3dx has the same 16-disc ring (ARCOS.md 6.2)
TARGET = 0.90


def agrees(ours: float, theirs: float, max_mm: float) -> bool:
    """Within max(150 mm, 15 % of AMRISim's); two no-echo readings agree."""
    if ours >= max_mm - 1 and theirs >= max_mm - 1:
        return True
    return abs(ours - theirs) <= max(150.0, 0.15 * theirs)


@pytest.fixture(scope="module")
def amrisim_readings(tmp_path_factory: pytest.TempPathFactory) -> dict:  # type: ignore[type-arg]
    """AMRISim's 16 ranges (mm) and true pose at every pose of POSES."""
    office = amrisim_dir() / "AMROffice.map"
    if not office.is_file():
        pytest.skip(f"{office} not found in the AMRISim build")
    log = tmp_path_factory.mktemp("amrisim") / "amrisim.log"
    rows = []
    with amrisim(office, MODEL, log) as port:
        client = ArcosTcp(port)
        try:
            reply = client.connect()
            subclass = reply[1:].split(b"\0")[2].decode()
            conv = params_for(subclass).range_conv
            for x, y, th in POSES:
                client.set_pose(x, y, th)
                client.packets(0.6)  # settle: readings taken before the move drain out
                raw = client.latest_sonar(0.8)
                true = client.sim_stat()
                rows.append({"pose": (x, y, th), "true": (true.x_mm, true.y_mm, true.th_deg),
                             "mm": [raw.get(d, -1) * conv for d in range(16)]})
        finally:
            client.close()
    return {"map": office, "subclass": subclass, "rows": rows}


def _ours(model: str, data: dict) -> list[list[float]]:  # type: ignore[type-arg]
    p = params_for(data["subclass"])
    sonar = SonarArray([(s.x_mm, s.y_mm, s.th_deg) for s in p.sonar_poses], model=model,
                       min_range_mm=p.sonar_min_range_mm, max_range_mm=p.sonar_max_range_mm)
    world = load_map(data["map"])
    return [sonar.measure(range(16), (r["true"][0], r["true"][1], math.radians(r["true"][2])),
                          world) for r in data["rows"]]


def _agreement(model: str, data: dict) -> tuple[float, int, float]:  # type: ignore[type-arg]
    max_mm = params_for(data["subclass"]).sonar_max_range_mm
    ok = n = shorter = 0
    for ours, row in zip(_ours(model, data), data["rows"], strict=True):
        for a, b in zip(ours, row["mm"], strict=True):
            if b < 0:
                continue  # no reading of this disc arrived
            n += 1
            ok += agrees(a, b, max_mm)
            shorter += a < b - max(150.0, 0.15 * b)
    return ok / n, n, shorter / n


def test_poses_were_reached(amrisim_readings: dict) -> None:  # type: ignore[type-arg]
    for row in amrisim_readings["rows"]:
        (x, y, th), (tx, ty, tth) = row["pose"], row["true"]
        assert math.hypot(tx - x, ty - y) <= 2.0, row
        assert abs((tth - th + 180) % 360 - 180) <= 1.0, row
        assert sum(v >= 0 for v in row["mm"]) == 16, row


@pytest.mark.parametrize("model", ["single", "closest"])
def test_sonar_agreement_with_amrisim(model: str, amrisim_readings: dict) -> None:  # type: ignore[type-arg]
    rate, n, shorter = _agreement(model, amrisim_readings)
    print(f"\n{model}: {100 * rate:.1f} % of {n} readings within max(150 mm, 15 %) of "
          f"AMRISim's at {len(POSES)} poses; ours shorter beyond that: {100 * shorter:.1f} %")
    out = os.environ.get("P2DX_INTEROP_REPORT")
    if out:
        with Path(out).open("a") as fh:
            fh.write(json.dumps({"test": "sonar", "model": model, "agreement": rate, "n": n,
                                 "shorter": shorter}) + "\n")
    if model == "single":
        assert rate >= TARGET
