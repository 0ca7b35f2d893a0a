"""The service flying through real ArduSub firmware (an ArduSub SITL binary named by
``ARDUSUB_SITL``) with the bundled REMUS 100 as the firmware's physics
(``auv-sitl --ardupilot-json``): ``auv-experiment --ardusub`` exactly as a user runs it.

The firmware runs at ``--speedup 4`` with the service on the firmware's clock (SYSTEM_TIME),
under the lockstep ceiling of about 8x on two cores; the vehicle's processes run below the
service's priority, so a busy computer slows the vehicle, not the service's answers
(docs/sitl-ardusub.md).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from auv_common.record import read, read_columns
from auv_lab.ardusub import ENV_BINARY, binary_from_env

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "config" / "scenarios"
SPEEDUP = "4"
BINARY = binary_from_env()

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.slow,
    pytest.mark.skipif(
        BINARY is None,
        reason=f"{ENV_BINARY} does not name an ArduSub SITL binary (build one with "
        "./waf configure --board sitl && ./waf sub; docs/sitl-ardusub.md)",
    ),
]


def _experiment(scenario: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "auv_lab.experiment", str(scenario), "--controller", "asmc",
         "--ardusub", str(BINARY), "--speedup", SPEEDUP, "--out", str(out), *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=400, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _service_events(run: Path) -> list[dict]:
    out = []
    for line in (run / "autopilot.log").read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out


@pytest.mark.timeout(450)
def test_paper_scenario_through_the_firmware_meets_the_spec(tmp_path: Path) -> None:
    _experiment(SCENARIOS / "paper.yaml", tmp_path)
    asmc = json.loads((tmp_path / "metrics.json").read_text())["asmc"]
    assert asmc["judged"] == "steps"
    (step,) = asmc["sections"]  # the paper's one step, judged by the same spec as the SITL's
    assert step["limits"]["settling_time_s"] == pytest.approx(1.35 * 10.0 / 0.85)
    assert len(step["pass"]) == 5
    print(
        "\nthrough ArduSub firmware: settling {settling_time_s:.2f} s, overshoot "
        "{overshoot_m:.3f} m, steady RMS {steady_rms_before_m:.3f} / {steady_rms_final_m:.3f} m, "
        "recovery {recovery_time_s:.2f} s".format(**step["metrics"])
    )
    assert all(step["pass"].values()) and asmc["meets_spec"] is True, step
    run = tmp_path / "asmc"
    firmware = json.loads((run / "firmware.json").read_text())
    assert firmware["version"].startswith("ArduSub V"), firmware["version"]
    report = (tmp_path / "report.md").read_text()
    assert "Through ArduSub firmware" in report and firmware["version"] in report
    # the service took its depth reference from the firmware: the calibrated ground
    # pressure and the sea water the runner set
    refs = [e for e in _service_events(run) if e.get("event") == "depth reference"]
    assert refs and refs[-1]["source"] == "BARO2_GND_PRESS, BARO_SPEC_GRAV", refs
    assert refs[-1]["spec_grav"] == pytest.approx(1.024, abs=1e-6)
    assert 100_000 < refs[-1]["surface_pa"] < 103_000
    # the whole 50 s dive at the 20 Hz tick, on the firmware's clock
    rec = read_columns(run / "flight.jsonl")
    assert len(rec["t_s"]) >= 0.98 * 50 * 20
    assert rec["t_s"][-1] == pytest.approx(50.0, abs=0.2)
    # every DO_SET_SERVO the firmware acknowledged: every tick of the dive `control`
    dive = read(run / "flight.jsonl")
    assert {(r["mode"], r["command_fate"]) for r in dive} == {("control", "accepted")}
    raw = read(run / "service-flight.jsonl")  # from the service's start
    assert "no_actuation" not in {r["mode"] for r in raw}, {r["command_fate"] for r in raw}
    # the truth agrees with what the service measured through the firmware's baro
    truth = [r for r in read(run / "truth.jsonl") if "depth_m" in r]
    assert truth[-1]["t_s"] == pytest.approx(50.0)
    assert abs(truth[-1]["depth_m"] - rec["depth_m"][-1]) < 0.1
    assert max(abs(r["fin_cmd_rad"]) for r in truth) > math.radians(5.0)  # servo 9 moved it


@pytest.mark.timeout(450)
def test_rc_override_through_the_firmware_is_echoed_from_the_start(tmp_path: Path) -> None:
    """``output.form: rc_override`` (SERVO9_FUNCTION 59, RCIN9: channel 9 passes the
    override through), a 3 m dive: the firmware's servo echo reads 0 until it shows the
    first override (0.52 s of firmware time measured), which is no evidence against it;
    every tick of the dive is ``control`` with the commands ``echoed``, none from the
    service's start ``no_actuation``."""
    config = yaml.safe_load((ROOT / "config" / "autopilot.yaml").read_text())
    config.setdefault("output", {})["form"] = "rc_override"
    cfg = tmp_path / "rc.yaml"
    cfg.write_text(yaml.safe_dump(config))
    scenario = tmp_path / "rc-dive.yaml"
    scenario.write_text(yaml.safe_dump({
        "name": "rc-dive", "judge": "steps", "duration_s": 20.0, "noise": True,
        "initial": {"speed_mps": 1.5},
        "events": [{"time_s": 0.0, "kind": "depth_target", "depth_m": 3.0}],
    }))  # fmt: skip
    _experiment(scenario, tmp_path / "out", "--config", str(cfg))
    run = tmp_path / "out" / "asmc"
    dive = read(run / "flight.jsonl")
    assert len(dive) >= 0.98 * 20 * 20
    assert {(r["mode"], r["command_fate"]) for r in dive} == {("control", "echoed")}
    raw = read(run / "service-flight.jsonl")  # from the service's start
    assert "no_actuation" not in {r["mode"] for r in raw}, {r["command_fate"] for r in raw}
    unconfirmed = sum(r["command_fate"] == "unconfirmed" for r in raw)
    print(f"\nRC override through ArduSub firmware: {unconfirmed} ticks unconfirmed at the start")
    truth = [r for r in read(run / "truth.jsonl") if "fin_cmd_rad" in r]
    assert max(abs(r["fin_cmd_rad"]) for r in truth) > math.radians(5.0)  # channel 9 moved it


@pytest.mark.timeout(450)
def test_jammed_fin_through_the_firmware_ends_in_surface_mode(tmp_path: Path) -> None:
    """The stern plane jams in the physics at 20 s as a dive to 10 m starts: the service's
    authority monitor says lost, asks the firmware for SURFACE (DO_SET_MODE 9), and the
    firmware's HEARTBEAT confirms custom_mode 9."""
    config = yaml.safe_load((ROOT / "config" / "autopilot.yaml").read_text())
    config["authority"] = {"action": "surface"}
    cfg = tmp_path / "surface.yaml"
    cfg.write_text(yaml.safe_dump(config))
    _experiment(SCENARIOS / "fin-stuck-dive.yaml", tmp_path / "out", "--config", str(cfg))
    run = tmp_path / "out" / "asmc"
    rows = read(run / "flight.jsonl")
    lost = [r["t_s"] for r in rows if r["authority_health"] == 2]
    assert lost, "the authority monitor never said lost"
    # never before the jam; found before the scenario's end (usually 1-2 s after the jam; up
    # to 7 s seen when the plane jammed where the heave's moment pitched the vehicle the way
    # the dive's command would have: an apparent response, docs/authority.md)
    print(f"\nthrough ArduSub firmware: lost {lost[0] - 20.0:.2f} s after the jam")
    assert 20.0 <= lost[0] < 30.0, lost[0]
    events = _service_events(run)
    assert any(e.get("event") == "surface mode requested" for e in events)
    assert any(e.get("event") == "surface mode confirmed" for e in events), events[-5:]
    firmware = json.loads((run / "firmware.json").read_text())
    modes = [mode for _, mode in firmware["modes"]]
    truth = [r for r in read(run / "truth.jsonl") if "fin_fault" in r]
    # MANUAL, then SURFACE; ArduSub's SURFACE mode hands over to ALT_HOLD (2) itself once
    # the vehicle is at the surface (ModeReason::SURFACE_COMPLETE), so a run that surfaces
    # before its end shows that too, and only then
    assert modes in ([19, 9], [19, 9, 2]), firmware["modes"]
    if modes[-1] == 2:
        assert truth[-1]["depth_m"] < 0.5, (firmware["modes"], truth[-1]["depth_m"])
    assert all(r["fin_fault"] == 1.0 for r in truth if r["t_s"] > 20.0)
