"""One fin limit: ``control.law.elevator_limit_rad`` is the clamp of every
output form; the PWM map's ``limit_rad`` is the servo's calibration, and a fin limit
beyond it is a configuration error, not silently reduced."""

from __future__ import annotations

import math

import pytest

from autopilot import config as config_mod
from autopilot.output import make_output
from auv_common.settings import ConfigError


class _Link:
    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> bool:
        self.sent.append(msg)
        return True

    def send_as(self, msg, sysid: int, compid: int) -> bool:
        return self.send(msg)


@pytest.mark.parametrize("form", ["servo", "rc_override", "actuator"])
def test_every_form_clamps_to_the_fin_limit_and_follows_a_live_change(form: str) -> None:
    cfg = config_mod.from_mapping(
        {"output": {"form": form}, "control": {"law": {"elevator_limit_deg": 12}}}, "t"
    )
    out = make_output(_Link(), cfg.output, (1, 1), cfg.control.law.elevator_limit_rad)
    assert out.command(math.radians(30)).angle_rad == pytest.approx(math.radians(12))
    new = config_mod.from_mapping(
        {"output": {"form": form}, "control": {"law": {"elevator_limit_deg": 8}}}, "t"
    )
    out.reconfigure(new.control.law.elevator_limit_rad)
    assert out.command(-1.0).angle_rad == pytest.approx(-math.radians(8))


def test_a_fin_limit_beyond_the_servos_travel_is_refused_by_name() -> None:
    with pytest.raises(ConfigError) as err:
        config_mod.from_mapping(
            {"output": {"pwm": {"limit_deg": 15}}, "control": {"law": {"elevator_limit_deg": 20}}},
            "v.yaml",
        )
    text = str(err.value)
    assert "control.law.elevator_limit_rad" in text and "output.pwm.limit_rad" in text
