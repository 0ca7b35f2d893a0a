"""``autopilot identify`` over MAVLink on a vehicle the shipped model was not written for.

The SITL flies REMUS with every hydrodynamic coefficient 0.6x at 1.1 m/s (the shipped
campaign config/campaigns/weak-remus.yaml), with sensor noise, +2 N net buoyancy and a
0.1 m/s current. ``identify`` starts from the shipped config, flies its manoeuvre through
the real service and writes OUT.yaml; the fixed-model smc then flies the paper scenario
(fair spec) with OUT.yaml over MAVLink and meets the spec; the SITL's ground truth shows
the manoeuvre inside its pitch limit and depth band.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from autopilot import config as config_mod
from auv_common.record import read_columns
from auv_common.shipped import shipped
from auv_lab.campaign.case import draw, run_mavlink, setup
from auv_lab.campaign.config import dump_yaml, load_campaign, plain
from sitl.plant import make_coefficients
from sitl.vehicle_config import load_vehicle
from tests.support.identify import fly_identify

REPO = Path(__file__).resolve().parents[2]
CAMPAIGN = REPO / "config" / "campaigns" / "weak-remus.yaml"
DEPTH_M = 5.0

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _identify(tmp: Path) -> tuple[int, Path, Path, dict, object]:
    """Fly identify on the campaign's plant; (exit code, OUT, truth, report, case)."""
    campaign = load_campaign(CAMPAIGN)
    case = setup(campaign, 0, draw(campaign, 0))
    vehicle = dict(campaign.vehicle_raw)
    vehicle["plant"] = plain(case.plant)
    vehicle["sensors"] = plain(case.sensors)
    dump_yaml(vehicle, tmp / "vehicle.yaml")
    scenario = {
        "name": "identify", "duration_s": 600.0, "noise": True,
        "initial": {"depth_m": 0.0, "speed_mps": case.plant_spec.speed_mps},
        "events": [
            {"time_s": 0.0, "kind": "buoyancy", "net_buoyancy_n": 2.0},
            {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
        ],
    }  # fmt: skip
    service = yaml.safe_load(campaign.service_config_path.read_text(encoding="utf-8"))
    telemetry = service.setdefault("telemetry", {})
    telemetry["speed_mps"] = case.plant_spec.speed_mps
    telemetry["surface_pa"], telemetry["spec_grav"] = (
        case.sensors.surface_pa,
        case.sensors.spec_grav,
    )
    dump_yaml(service, tmp / "in.yaml")
    out, truth = tmp / "out.yaml", tmp / "truth.jsonl"
    code, log = fly_identify(tmp, scenario, [
        "--config", str(tmp / "in.yaml"), "--out", str(out), "--depth-m", str(DEPTH_M),
        "--record", str(tmp / "identify.jsonl"),
    ], seed=3, vehicle=tmp / "vehicle.yaml", truth=truth)  # fmt: skip
    assert code == 0, log[-3000:]
    report = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    return code, out, truth, report, (campaign, case)


def test_identify_then_fixed_model_smc_meets_the_spec_on_a_weaker_vehicle(tmp_path: Path) -> None:
    _, out, truth_path, report, (campaign, case) = _identify(tmp_path)
    # OUT is a complete service config the service loads, with the fin identified
    cfg = config_mod.load(str(out))
    written = report["written"]
    assert written["m_uu_delta_kg"]["determined"], written
    assert cfg.control.vehicle.m_uu_delta_kg == pytest.approx(written["m_uu_delta_kg"]["written"])
    # the identified fin effectiveness at 1.1 m/s against the SITL's (coupled) one
    u = case.plant_spec.speed_mps
    k = make_coefficients(case.plant, u)
    beta_true = k.i21 * k.z_fin + k.i22 * k.m_fin
    beta_id = report["structures"]["paper"]["continuous_at_speed"][f"{u:g}"]["beta"]
    assert beta_id == pytest.approx(beta_true, rel=0.15)
    for s in report["structures"].values():
        assert s["held_out_pitch_error_1s_deg"] < 1.0
    # the manoeuvre inside its envelope, on the SITL's ground truth
    truth = read_columns(truth_path)
    man = report["manoeuvres"][0]
    assert len(man["windows"]) == 6
    t0, t1 = man["windows"][0]["start_s"], man["windows"][-1]["end_s"]
    sel = (truth["t_s"] >= t0) & (truth["t_s"] < t1)
    assert sel.sum() > 1000
    assert np.max(np.abs(truth["pitch_rad"][sel])) <= math.radians(man["pitch_limit_deg"])
    assert np.max(np.abs(truth["depth_m"][sel] - DEPTH_M)) <= man["depth_band_m"]
    # the fixed-model smc flies the paper scenario with OUT and meets the fair spec
    data = yaml.safe_load(CAMPAIGN.read_text(encoding="utf-8"))
    data.update(scenario=str(campaign.scenario_path), vehicle=str(campaign.vehicle_path),
                service_config=str(out), controllers=["smc"], cases=1)  # fmt: skip
    after = load_campaign(dump_yaml(data, tmp_path / "after.yaml"))
    after_case = setup(after, 0, draw(after, 0))
    metrics, lost = run_mavlink(after, after_case, "smc")
    verdict = after_case.plant_spec.judge(metrics)
    assert all(verdict.values()), (verdict, metrics)
    assert not lost


def test_identify_aborts_on_lost_depth_data_and_writes_nothing(tmp_path: Path) -> None:
    """A depth dropout in the middle of the excitation: the service's stale-data failsafe
    takes the elevator, the manoeuvre aborts (exit 2) and no OUT.yaml is written."""
    scenario = {
        "name": "identify-dropout", "duration_s": 600.0, "noise": True,
        "initial": {"depth_m": 0.0, "speed_mps": 1.5},
        "events": [{"time_s": 45.0, "kind": "sensor_dropout", "sensor": "depth",
                    "duration_s": 3.0}],
    }  # fmt: skip
    service = {"telemetry": {"surface_pa": 102000.0, "spec_grav": 1.0}}
    dump_yaml(service, tmp_path / "in.yaml")
    out = tmp_path / "out.yaml"
    args = ["--config", str(tmp_path / "in.yaml"), "--out", str(out)]
    code, log = fly_identify(tmp_path, scenario, args, seed=4, timeout_s=300.0)
    assert code == 2, log[-3000:]
    assert "aborted: the service was not in control (failsafe) at t = 45." in log
    assert "s, excite;" in log  # the dropout came while the fin was being excited
    assert "nothing written" in log
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_two_speeds_fit_one_speed_scaled_model_whose_fin_matches_the_sitl_at_both(
    tmp_path: Path,
) -> None:
    """``--speeds 1.2 1.8`` with VFR_HUD speed: the manoeuvre is flown at 1.2 m/s, holds
    until the vehicle runs at 1.8 m/s (a scenario speed change, as a mission would make
    it), is flown again, and one set of coefficients (``beta = c_d u^2``) fits both."""
    scenario = {
        "name": "identify-two-speeds", "duration_s": 900.0, "noise": True,
        "initial": {"depth_m": 0.0, "speed_mps": 1.2},
        "events": [
            {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
            {"time_s": 120.0, "kind": "set_speed", "speed_mps": 1.8},
        ],
    }  # fmt: skip
    telemetry = {"surface_pa": 102000.0, "spec_grav": 1.0, "speed_source": "vfr_hud",
                 "speed_mps": 1.2}  # fmt: skip
    dump_yaml({"telemetry": telemetry}, tmp_path / "in.yaml")
    out = tmp_path / "out.yaml"
    code, log = fly_identify(tmp_path, scenario, [
        "--config", str(tmp_path / "in.yaml"), "--out", str(out), "--speeds", "1.2", "1.8",
    ], seed=3)  # fmt: skip
    assert code == 0, log[-3000:]
    report = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert [len(m["windows"]) for m in report["manoeuvres"]] == [6, 6]
    # the second manoeuvre started only once the vehicle ran at the second speed
    assert report["manoeuvres"][1]["windows"][0]["start_s"] > 120.0
    paper = report["structures"]["paper"]
    assert paper["speeds_mps"] == pytest.approx([1.2, 1.8])
    plant = load_vehicle(shipped("vehicles/remus100.yaml")).plant
    for u in (1.2, 1.8):
        k = make_coefficients(plant, u)
        beta_true = k.i21 * k.z_fin + k.i22 * k.m_fin
        assert paper["continuous_at_speed"][f"{u:g}"]["beta"] == pytest.approx(beta_true, rel=0.15)
    assert report["written"]["m_uu_delta_kg"]["determined"]
    config_mod.load(str(out))
