"""Declared settings: every problem named with file, key and bound; units converted at load."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from auv_common.settings import (
    ConfigError,
    build,
    iter_params,
    load_yaml,
    param,
    replace_path,
    section,
)


@dataclass(frozen=True)
class Inner:
    gain: float = param(1.0, lo=0.0, hi=10.0, unit="1")
    limit_rad: float = param(0.2, lo=0.0, hi=0.5, unit="rad")


@dataclass(frozen=True)
class Outer:
    tick_hz: float = param(20.0, lo=1.0, hi=400.0, unit="Hz")
    mode: str = param("asmc", choices=("asmc", "pid"))
    poles: tuple[float, ...] = param((0.9, 0.95), lo=0.0, hi=1.0)
    count: int = param(3, lo=1, hi=5)
    inner: Inner = section(Inner)


def test_defaults_when_mapping_is_empty() -> None:
    cfg = build(Outer, {}, "x.yaml")
    assert cfg.tick_hz == 20.0 and cfg.inner.gain == 1.0 and cfg.poles == (0.9, 0.95)


def test_every_problem_is_listed_with_file_key_and_bound() -> None:
    with pytest.raises(ConfigError) as err:
        build(Outer, {"tick_hz": 1000, "bogus": 1, "inner": {"gain": -1}, "count": 2.5}, "a.yaml")
    text = str(err.value)
    assert "a.yaml: tick_hz: 1000 is above the maximum 400" in text
    assert "a.yaml: bogus: unknown key" in text
    assert "a.yaml: inner.gain: -1 is below the minimum 0" in text
    assert "a.yaml: count: expected an integer" in text
    assert len(err.value.problems) == 4


def test_degrees_are_converted_and_bounds_reported_in_degrees() -> None:
    cfg = build(Outer, {"inner": {"limit_deg": 10}}, "d.yaml")
    assert math.isclose(cfg.inner.limit_rad, math.radians(10))
    with pytest.raises(ConfigError, match=r"inner.limit_deg: 40 is above the maximum 28.6479"):
        build(Outer, {"inner": {"limit_deg": 40}}, "d.yaml")


def test_choices_and_sequence_items_are_checked() -> None:
    with pytest.raises(ConfigError) as err:
        build(Outer, {"mode": "lqr", "poles": [0.5, 1.5]}, "c.yaml")
    text = str(err.value)
    assert "mode: 'lqr' is not one of asmc, pid" in text
    assert "poles[1]: 1.5 is above the maximum 1" in text


def test_unreadable_and_unparsable_files_are_config_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_yaml(tmp_path / "missing.yaml", Outer)
    bad = tmp_path / "bad.yaml"
    bad.write_text("tick_hz: [1,\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(bad, Outer)


def test_runtime_replace_keeps_bounds_and_leaves_original() -> None:
    cfg = build(Outer, {}, "x.yaml")
    new = replace_path(cfg, "inner.gain", 2.5)
    assert new.inner.gain == 2.5 and cfg.inner.gain == 1.0
    with pytest.raises(ConfigError, match="inner.gain: 11 is above the maximum 10"):
        replace_path(cfg, "inner.gain", 11)
    with pytest.raises(ConfigError, match="unknown key"):
        replace_path(cfg, "inner.nope", 1)


def test_iter_params_flattens_sections_with_units() -> None:
    keys = {p.key: p for p in iter_params(Outer)}
    assert keys["inner.limit_rad"].unit == "rad"
    assert keys["tick_hz"].hi == 400.0


@dataclass(frozen=True)
class Named:
    gain: float = param(1.0, mavlink="GAIN", live=True)
    poles: tuple[float, ...] = param((0.9, 0.95), mavlink="POLE{n}", live=True)
    pair: tuple[float, float] = param((1.0, 2.0), mavlink=("FWD", "AFT"), live=True)
    unnamed: float = param(0.5, live=True)


@dataclass(frozen=True)
class Vehicle:
    left: Named = section(Named, mavlink="L")
    right: Named = section(Named, mavlink="R")


def test_mavlink_names_take_their_sections_prefixes() -> None:
    infos = {p.key: p for p in iter_params(Vehicle, mavlink="VEH")}
    assert infos["left.gain"].mavlink_names() == ("VEH_L_GAIN",)
    assert infos["right.gain"].mavlink_names() == ("VEH_R_GAIN",)
    assert infos["left.poles"].mavlink_names(3) == ("VEH_L_POLE1", "VEH_L_POLE2", "VEH_L_POLE3")
    assert infos["right.pair"].mavlink_names(2) == ("VEH_R_FWD", "VEH_R_AFT")


def test_a_setting_without_enough_mavlink_names_is_an_error_naming_it() -> None:
    infos = {p.key: p for p in iter_params(Vehicle)}
    with pytest.raises(ValueError, match=r"left\.unnamed: no MAVLink name declared"):
        infos["left.unnamed"].mavlink_names()
    with pytest.raises(ValueError, match=r"right\.pair: 3 elements but 2 MAVLink names"):
        infos["right.pair"].mavlink_names(3)
    with pytest.raises(ValueError, match=r"left\.gain: a tuple needs names or a pattern"):
        infos["left.gain"].mavlink_names(2)
