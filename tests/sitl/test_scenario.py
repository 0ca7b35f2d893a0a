"""Scenario and vehicle files: shipped files load as specified; bad files name key and bound."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from auv_common.settings import ConfigError
from sitl.scenario import EVENT_KINDS, load_scenario, scenario_from_mapping
from sitl.vehicle_config import (
    DEFAULT_VEHICLE_PATH,
    PlantConfig,
    SensorConfig,
    load_vehicle,
    vehicle_from_mapping,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "config" / "scenarios"


def test_paper_scenario_is_the_papers_experiment() -> None:
    sc = load_scenario(SCENARIOS / "paper.yaml")
    assert sc.duration_s == 50.0 and sc.noise is True
    assert sc.initial.depth_m == 0.0 and sc.initial.speed_mps == 1.5
    by_kind = {e.kind: e for e in sc.events}
    assert by_kind["depth_target"].time_s == 0.0 and by_kind["depth_target"].params["depth_m"] == 10
    assert by_kind["scale_coefficients"].time_s == 25.0
    assert by_kind["scale_coefficients"].params["factor"] == 1.25
    assert by_kind["displace_depth"].time_s == 25.0
    assert by_kind["displace_depth"].params["delta_m"] == 0.5
    assert by_kind["current"].time_s == 0.0
    assert by_kind["current"].params["vertical_mps"] == 0.1
    assert by_kind["buoyancy"].params["net_buoyancy_n"] == 2.0


def test_hold_and_dropout_scenarios_load_as_described() -> None:
    hold = load_scenario(SCENARIOS / "hold.yaml")
    assert hold.noise is False and hold.duration_s == 30.0 and hold.initial.depth_m == 5.0
    assert [(e.kind, e.params["depth_m"]) for e in hold.events] == [("depth_target", 5.0)]
    drop = load_scenario(SCENARIOS / "dropout.yaml")
    (ev,) = [e for e in drop.events if e.kind == "sensor_dropout"]
    assert ev.params == {"sensor": "all", "duration_s": 2.0}
    assert 0.0 < ev.time_s < drop.duration_s - 2.0


def test_every_event_kind_of_the_contract_is_declared() -> None:
    assert set(EVENT_KINDS) == {
        "depth_target",
        "scale_coefficients",
        "displace_depth",
        "set_speed",
        "current",
        "buoyancy",
        "sensor_dropout",
        "sensor_freeze",
        "sensor_glitch",
        "link_loss",
        "read_stall",
        "servo_function",
        "fin_stuck",
        "fin_disconnected",
        "fin_gain",
        "fc_param",
        "speed_reading",
    }


def test_events_are_sorted_by_time_keeping_file_order_for_ties() -> None:
    sc = scenario_from_mapping(
        {
            "duration_s": 10,
            "events": [
                {"time_s": 5, "kind": "displace_depth", "delta_m": 1},
                {"time_s": 1, "kind": "depth_target", "depth_m": 3},
                {"time_s": 5, "kind": "displace_depth", "delta_m": 2},
            ],
        },
        "x.yaml",
    )
    assert [(e.time_s, e.params.get("delta_m")) for e in sc.events] == [
        (1.0, None),
        (5.0, 1.0),
        (5.0, 2.0),
    ]


def test_degrees_are_converted_at_load() -> None:
    sc = scenario_from_mapping({"initial": {"pitch_deg": 10}}, "x.yaml")
    assert sc.initial.pitch_rad == pytest.approx(math.radians(10))


def _problems(data: object, tmp_path: Path) -> list[str]:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    return [str(p) for p in exc.value.problems]


def test_bad_scenario_reports_every_problem_with_file_key_and_bound(tmp_path: Path) -> None:
    probs = _problems(
        {
            "duration_s": 20,
            "events": [
                {"time_s": 1, "kind": "depth_target", "depth_m": -3},
                {"time_s": 2, "kind": "depth_target", "depht_m": 3},
                {"time_s": 30, "kind": "displace_depth", "delta_m": 0.5},
                {"time_s": 3, "kind": "sensor_dropout", "sensor": "sonar"},
                {"time_s": 4, "kind": "teleport"},
            ],
        },
        tmp_path,
    )
    text = "\n".join(probs)
    assert all("bad.yaml" in p for p in probs)
    assert "events[0].depth_m: -3 is below the minimum 0" in text
    assert "events[1].depht_m: unknown key" in text
    assert "events[2].time_s: 30 is above the maximum 20 (duration_s)" in text
    assert "events[3].sensor: 'sonar' is not one of depth, attitude, all" in text
    assert "events[4].kind: 'teleport' is not one of" in text
    assert len(probs) == 5


def test_bad_header_and_missing_fields_are_named(tmp_path: Path) -> None:
    probs = _problems(
        {
            "duration_s": 0,
            "initial": {"pitch_deg": 120},
            "events": [{"kind": "depth_target", "depth_m": 1}, {"time_s": 1}],
        },
        tmp_path,
    )
    text = "\n".join(probs)
    assert "duration_s: 0 is below the minimum 0.05" in text
    assert "initial.pitch_deg: 120 is above the maximum 80" in text
    assert "events[0].time_s: a value is required" in text
    assert "events[1].kind: a value is required" in text


def test_unreadable_and_unparsable_files_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("events: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(bad)


def test_vehicle_file_holds_every_declared_coefficient_equal_to_the_defaults() -> None:
    data = yaml.safe_load(DEFAULT_VEHICLE_PATH.read_text())
    plant_keys = {k.replace("_deg", "_rad") for k in data["plant"]}
    sensor_keys = {k.replace("_degps", "_radps").replace("_deg", "_rad") for k in data["sensors"]}
    assert plant_keys == {f.name for f in dataclasses.fields(PlantConfig)}
    assert sensor_keys == {f.name for f in dataclasses.fields(SensorConfig)}
    vehicle = load_vehicle(DEFAULT_VEHICLE_PATH)
    for f in dataclasses.fields(PlantConfig):
        assert getattr(vehicle.plant, f.name) == pytest.approx(f.default), f.name
    for f in dataclasses.fields(SensorConfig):
        assert getattr(vehicle.sensors, f.name) == pytest.approx(f.default), f.name


def test_vehicle_file_skips_the_mavlink_section_but_rejects_unknown_sections() -> None:
    cfg = vehicle_from_mapping({"plant": {"buoyancy_n": 299.0}, "mavlink": {"x": 1}}, "v.yaml")
    assert cfg.plant.net_buoyancy_n == 0.0
    with pytest.raises(ConfigError, match="v.yaml: plnt: unknown key"):
        vehicle_from_mapping({"plnt": {}}, "v.yaml")
    with pytest.raises(ConfigError, match="plant.fin_limit_deg: 60 is above the maximum 45"):
        vehicle_from_mapping({"plant": {"fin_limit_deg": 60}}, "v.yaml")
