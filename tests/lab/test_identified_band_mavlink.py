"""The identification fit as a band for the online estimate, over MAVLink: ``autopilot
identify`` on the shipped REMUS at the paper scenario's 1.5 m/s (its +2 N, 0.1 m/s
current and noise), then ``auv-experiment paper --identified OUT.json``. The fit's b band
holds the SITL's fin effectiveness (with its mass-matrix coupling); the report judges the
online estimate against it per segment."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from auv_lab import estimation
from sitl.plant import make_coefficients
from sitl.vehicle_config import load_vehicle
from tests.support.identify import fly_identify

ROOT = Path(__file__).resolve().parents[2]
T = 0.05

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _identify(tmp: Path) -> Path:
    scenario = {
        "name": "identify-paper", "duration_s": 600.0, "noise": True,
        "initial": {"depth_m": 0.0, "speed_mps": 1.5},
        "events": [
            {"time_s": 0.0, "kind": "buoyancy", "net_buoyancy_n": 2.0},
            {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
        ],
    }  # fmt: skip
    out = tmp / "out.yaml"
    code, log = fly_identify(tmp, scenario, [
        "--config", str(ROOT / "config" / "autopilot.yaml"), "--out", str(out),
        "--depth-m", "5",
    ], seed=3)  # fmt: skip
    assert code == 0, log[-3000:]
    return out.with_suffix(".json")


def test_the_identification_band_holds_the_sitls_fin_and_the_report_judges_the_estimate(
    tmp_path: Path,
) -> None:
    fit = json.loads(_identify(tmp_path).read_text(encoding="utf-8"))
    band = estimation.identified_band(fit, 1.5, T)
    k = make_coefficients(load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml").plant, 1.5)
    coupled_b = T * T * (k.i21 * k.z_fin + k.i22 * k.m_fin)
    assert abs(band.paper[2] - coupled_b) <= band.half95[2], (band, coupled_b)
    assert band.half95[2] < 0.1 * abs(band.paper[2])  # and it is narrow: a real statement
    out = tmp_path / "paper"
    proc = subprocess.run(
        [sys.executable, "-m", "auv_lab.experiment", "paper", "--controller", "asmc",
         "--out", str(out), "--identified", str(tmp_path / "out.json")],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    page = (out / "report.md").read_text(encoding="utf-8")
    assert f"identification fit at 1.5 m/s: a1 {band.paper[0]:.4f} +- {band.half95[0]:.4f}" in page
    for seg in ("0-25 s", "25-49.95 s"):
        assert f"asmc, {seg}, identification fit: a1 " in page
    assert (out / "estimate_band.png").read_bytes()[:4] == b"\x89PNG"
    # the online b leaves the identified fin for good within the first seconds (measured:
    # inside on 2 % of the first segment's ticks, never after the first second)
    first = page.split("asmc, 0-25 s, identification fit: ")[1].split(". asmc, ")[0]
    b_words = first.split("; b ")[1]
    share = float(b_words.split(" % inside")[0])
    assert share < 10.0 and b_words.rstrip(".").endswith("stays from never"), first
