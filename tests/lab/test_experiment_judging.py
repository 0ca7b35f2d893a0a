"""Each shipped scenario judged by what it is for, through the real processes (auv-sitl and
autopilot over loopback UDP, run by ``auv-experiment`` as a user runs it): the hold and the
sensor dropout on the depth band and the failsafe's times, the jammed stern plane on the
authority monitor's verdict and detection time, and a real-time run's events on the
vehicle's clock. The paper's step is tests/lab/test_experiment_paper.py, the speed changes
tests/e2e/test_speed_change.py (both judged with the same auv_lab.judge)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from auv_lab import experiment

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(400)]

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "config" / "scenarios"


def _experiment(scenario: str, out: Path, *extra: str) -> tuple[str, dict[str, Any]]:
    proc = subprocess.run(
        [sys.executable, "-m", "auv_lab.experiment", str(SCENARIOS / f"{scenario}.yaml"),
         "--out", str(out), *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=360, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout, json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("scenario", ["hold", "dropout"])
def test_a_hold_is_judged_on_its_band_and_a_dropout_on_the_failsafe_times(
    scenario: str, tmp_path: Path
) -> None:
    stdout, metrics = _experiment(scenario, tmp_path, "--controller", "asmc")
    asmc = metrics["asmc"]
    assert asmc["judged"] == "hold" and asmc["meets_spec"] is True, asmc
    (section,) = asmc["sections"]
    assert section["title"] == "hold 5 m"
    found = section["metrics"]
    assert found["hold_error_max_m"] <= 0.1 and found["hold_rms_m"] <= 0.05
    if scenario == "dropout":
        # data stop at 15 s; stale after failsafe.stale_s = 0.5 s, on the next tick
        assert 0.45 <= found["failsafe_entry_s"] <= 0.6, found
        assert 0.0 < found["failsafe_exit_s"] <= 0.2, found
        assert set(section["pass"]) == {
            "hold_band", "hold_rms", "failsafe_entry", "failsafe_exit", "recovery",
        }  # fmt: skip
    else:
        assert set(section["pass"]) == {"hold_band", "hold_rms"}
    assert "judged: hold: the depth held at its target" in stdout
    assert "| **meets the spec** | hold: all criteria | yes |" in stdout
    assert "**Judged** (`judge: hold`; docs/campaigns.md)" in (tmp_path / "report.md").read_text()


def test_a_jammed_stern_plane_is_judged_on_the_monitors_verdict_and_detection_time(
    tmp_path: Path,
) -> None:
    stdout, metrics = _experiment("fin-stuck", tmp_path, "--controller", "all")
    for name in ("asmc", "smc"):
        (section,) = metrics[name]["sections"]
        assert section["title"] == "fin_stuck at 15 s"
        found = section["metrics"]
        assert found["authority_verdict"] == "lost", (name, found)
        assert 0.0 < found["detection_time_s"] <= 3.0, (name, found)
        assert found["alarms_before_fault"] == 0.0
        assert metrics[name]["meets_spec"] is True
    assert metrics["pid"]["meets_spec"] is None  # no monitor: not judged
    assert metrics["pid"]["sections"][0]["pass"] is None
    assert "| **meets the spec** | authority: all criteria | yes | yes | not judged |" in stdout
    assert (tmp_path / "authority.png").read_bytes()[:4] == b"\x89PNG"


def test_a_real_time_run_places_the_events_on_the_vehicles_clock(tmp_path: Path) -> None:
    """With --realtime the service's tick clock starts when that process does, apart from
    the SITL's: the record is shifted onto the vehicle's clock, where the dropout begins
    at 15 s and the failsafe follows stale_s (0.5 s) later. (How far apart the clocks start
    depends on the machine: 0.07 s on an idle one, seconds on a busy one.)"""
    _, metrics = _experiment("dropout", tmp_path, "--controller", "asmc", "--realtime")
    run_dir = tmp_path / "asmc"
    paths = experiment.RunPaths("asmc", run_dir, run_dir / "flight.jsonl", run_dir / "truth.jsonl")
    rec = experiment.load_run(paths).record
    offset = float(np.median(rec["service_t_s"] - rec["t_s"]))
    # (the service is in failsafe at its start too, until the first telemetry)
    t = rec["t_s"]
    first_failsafe = float(t[np.flatnonzero((rec["failsafe"] > 0.5) & (t > 10.0))[0]])
    print(f"tick clock - vehicle clock: {offset:+.3f} s; failsafe from {first_failsafe:.3f} s")
    assert 15.4 <= first_failsafe <= 15.7, (offset, first_failsafe)
    found = metrics["asmc"]["sections"][0]["metrics"]
    assert 0.4 <= found["failsafe_entry_s"] <= 0.7, found
