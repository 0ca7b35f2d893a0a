"""The paper's experiment through the real processes (auv-sitl + autopilot over UDP).

Runs ``auv-experiment`` exactly as ``make demo`` does (adaptive SMC only, to keep the
suite short) and judges the service's own flight record with the project's one spec
(``auv_lab.spec.plant_spec``: settling within 1.35 x dz / (u sin theta_max + w_c) at this
plant's speed and current, overshoot, steady RMS, recovery), and that the report was
written.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from auv_common.record import read_columns
from auv_lab.metrics import compute_metrics
from auv_lab.spec import plant_spec
from sitl.scenario import disturbance_times_s, load_scenario
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "config" / "scenarios" / "paper.yaml"


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    proc = subprocess.run(
        [sys.executable, "-m", "auv_lab.experiment", str(PAPER), "--controller", "asmc",
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=240, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "judged: steps: each depth change" in proc.stdout  # what was judged, then the table
    assert "| **step 1: 0 -> 10 m at 0 s** |" in proc.stdout
    assert "| **meets the spec** | steps: all criteria | yes |" in proc.stdout
    return out


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.timeout(300)
def test_adaptive_smc_meets_the_spec_over_mavlink(paper_run: Path) -> None:
    rec = read_columns(paper_run / "asmc" / "flight.jsonl")
    scenario = load_scenario(PAPER)
    m = compute_metrics(rec, disturbance_times_s(scenario))
    plant = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml").plant
    spec = plant_spec(scenario, plant, ControlConfig().governor.theta_max_rad)
    # 10 m at 1.5 m/s, theta_max 30 deg, 0.1 m/s current along the dive: 11.76 s bound
    assert math.isclose(spec.settling_bound_s, 10.0 / (1.5 * 0.5 + 0.1), rel_tol=1e-9)
    verdict = spec.judge(m)
    assert set(verdict) == {"settling", "overshoot", "steady_before", "steady_final", "recovery"}
    assert all(verdict.values()), (verdict, m, spec)
    # The whole 50 s ran at the 20 Hz tick, one record line per tick.
    assert len(rec["t_s"]) >= 0.98 * scenario.duration_s * 20
    limit = ControlConfig().law.elevator_limit_rad
    u = rec["elevator_cmd_rad"]
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= limit + 1e-9)
    # the drift the law flies with is in the record: learnt in the dive's cruise, the 0.1 m/s
    # current down less the +2 N vehicle's rise (about 0.06 m/s in-process; 0.00-0.01 by
    # 10 s without the cruise learning)
    t, drift = rec["t_s"], rec["drift_mps"]
    cruise_end = drift[(t > 8.0) & (t < 12.0)]
    assert len(cruise_end) and np.all((cruise_end > 0.03) & (cruise_end < 0.15)), cruise_end


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.timeout(300)
def test_report_holds_metrics_and_every_figure(paper_run: Path) -> None:
    metrics = json.loads((paper_run / "metrics.json").read_text())
    assert set(metrics) == {"asmc"}
    asmc = metrics["asmc"]
    assert asmc["judged"] == "steps" and asmc["meets_spec"] is True
    (step,) = asmc["sections"]
    assert step["title"] == "step 1: 0 -> 10 m at 0 s"
    assert step["limits"]["settling_time_s"] == pytest.approx(1.35 * 10.0 / 0.85)
    assert 0 < step["metrics"]["settling_time_s"] <= step["limits"]["settling_time_s"]
    assert all(step["pass"].values()) and len(step["pass"]) == 5
    for name in ("depth", "pitch", "elevator", "estimation_error", "estimate_band", "sliding"):
        png = paper_run / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"({name}.png)" in (paper_run / "report.md").read_text()
    page = (paper_run / "report.md").read_text()
    assert "**Judged** (`judge: steps`; docs/campaigns.md)" in page
    # the estimate against the windowed fit's band, per segment, the change at 25 s
    for segment in ("asmc, 0-25 s, windowed fit: a1 ", "asmc, 25-49.95 s, windowed fit: a1 "):
        assert segment in page
