"""Control configuration: declared defaults, bounds, units at load, and the factory."""

from __future__ import annotations

import math

import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.controllers import SlidingModeController
from autopilot.control.factory import make_controller
from autopilot.control.pid import CascadedPid
from auv_common.settings import ConfigError, build, iter_params


def test_factory_builds_each_controller_by_name() -> None:
    cfg = ControlConfig()
    asmc, smc, pid = (make_controller(cfg, n) for n in ("asmc", "smc", "pid"))
    assert isinstance(asmc, SlidingModeController) and asmc.adaptive and asmc.name == "asmc"
    assert isinstance(smc, SlidingModeController) and not smc.adaptive and smc.name == "smc"
    assert isinstance(pid, CascadedPid) and pid.name == "pid"
    assert make_controller(build(ControlConfig, {"controller": "pid"}, "c.yaml")).name == "pid"
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller(cfg, "lqr")


def test_degrees_bounds_and_unknown_keys_are_checked_at_load() -> None:
    cfg = build(
        ControlConfig,
        {"governor": {"theta_max_deg": 25}, "law": {"elevator_limit_deg": 15}},
        "c.yaml",
    )
    assert cfg.governor.theta_max_rad == pytest.approx(math.radians(25))
    assert cfg.law.elevator_limit_rad == pytest.approx(math.radians(15))
    with pytest.raises(ConfigError) as err:
        build(
            ControlConfig,
            {
                "controller": "lqr",
                "law": {"bogus": 1},
                "surface": {"sliding_poles_per_s": [0.5, -1, -1]},
            },
            "c.yaml",
        )
    text = str(err.value)
    assert "c.yaml: controller: 'lqr' is not one of asmc, smc, pid" in text
    assert "c.yaml: law.bogus: unknown key" in text
    assert "c.yaml: surface.sliding_poles_per_s[0]: 0.5 is above the maximum -0.01" in text


def test_every_parameter_is_declared_with_a_doc_and_bounds_where_numeric() -> None:
    for p in iter_params(ControlConfig):
        assert p.doc, p.key
        if p.kind is float:
            assert p.lo is not None and p.hi is not None, p.key
            assert p.lo <= p.default <= p.hi, p.key


def test_too_few_sliding_poles_is_an_error() -> None:
    with pytest.raises(ConfigError, match="needs 3 poles"):
        build(ControlConfig, {"surface": {"sliding_poles_per_s": [-1.0, -0.5]}}, "c.yaml")
    assert build(
        ControlConfig,
        {"surface": {"integral": False, "sliding_poles_per_s": [-1.0, -0.5]}},
        "c.yaml",
    )
