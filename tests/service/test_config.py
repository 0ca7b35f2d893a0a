"""Service config: frozen, typed, every problem named with file, key and bound."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot import cli
from autopilot.config import ServiceConfig, load
from auv_common.settings import ConfigError


def test_shipped_config_is_valid_and_keeps_control_defaults() -> None:
    cfg = load("config/autopilot.yaml")
    default = load(None)
    assert cfg.control == default.control  # control defaults are not duplicated in YAML
    assert cfg.link.source_component == 191
    assert math.isclose(cfg.failsafe.max_pitch_rad, math.radians(45))


def test_the_service_config_cannot_be_changed_in_place() -> None:
    cfg = load(None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tick_hz = 10.0  # type: ignore[misc]


def test_every_problem_names_file_key_and_bound(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "tick_hz: 500\n"
        "bogus: 1\n"
        "failsafe: {stale_s: -1, safe_mode: dive}\n"
        "output: {servo: 40}\n"
        "control: {law: {switching_gain_radps: 20}}\n"
    )
    with pytest.raises(ConfigError) as err:
        load(bad)
    text = str(err.value)
    assert f"{bad}: tick_hz: 500 is above the maximum 200" in text
    assert f"{bad}: bogus: unknown key" in text
    assert f"{bad}: failsafe.stale_s: -1 is below the minimum 0.01" in text
    assert f"{bad}: failsafe.safe_mode: 'dive' is not one of trim, nose_up" in text
    assert f"{bad}: output.servo: 40 is above the maximum 16" in text
    assert f"{bad}: control.law.switching_gain_radps: 20 is above the maximum 10" in text


def test_cross_field_rules_name_the_key_and_the_other_bound(tmp_path) -> None:
    bad = tmp_path / "cross.yaml"
    bad.write_text("tick_hz: 50\ntelemetry: {attitude_hz: 20}\ngcs: {target_max_m: 200}\n")
    with pytest.raises(ConfigError) as err:
        load(bad)
    text = str(err.value)
    assert "telemetry.attitude_hz: 20 is below the minimum 50 (tick_hz" in text
    assert "gcs.target_max_m: 200 is above the maximum 100 (failsafe.max_depth_m)" in text


def test_check_config_exit_codes_and_listing(tmp_path, capsys) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("tick_hz: 25\n")
    assert cli.main(["check-config", str(good)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("failsafe: {max_depth_m: 0.1}\nlink: {source_component: 300}\n")
    assert cli.main(["check-config", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "failsafe.max_depth_m: 0.1 is below the minimum 0.5" in err
    assert "link.source_component: 300 is above the maximum 255" in err


def test_run_refuses_a_bad_file_before_touching_the_network(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("clock: sundial\n")
    assert cli.main(["run", "--config", str(bad)]) == 1
    assert "clock: 'sundial' is not one of wall, vehicle" in capsys.readouterr().err
    assert cli.main(["run", "--connect", "carrier-pigeon"]) == 1


def test_degrees_in_yaml_become_radians() -> None:
    from autopilot.config import from_mapping

    cfg = from_mapping({"failsafe": {"nose_up_deg": 3}}, "t")
    assert isinstance(cfg, ServiceConfig)
    assert math.isclose(cfg.failsafe.nose_up_rad, math.radians(3))
