"""Gains from the vehicle's model (autopilot/control/design.py): the sliding poles follow the
vehicle's fin authority relative to REMUS's, and REMUS keeps its declared configuration."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from autopilot.config import load
from autopilot.control.config import ControlConfig
from autopilot.control.controllers import SlidingModeController
from autopilot.control.design import authority_ratio, derive, design_gains

ROOT = Path(__file__).resolve().parents[2]
DECLARED = ControlConfig()


def _vehicle(cfg: ControlConfig = DECLARED, **changes: float) -> ControlConfig:
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, **changes))


def test_remus_flies_its_declared_configuration_at_any_nominal_speed() -> None:
    assert design_gains(DECLARED) is DECLARED
    for speed in (0.8, 1.5, 2.5):
        cfg = _vehicle(nominal_speed_mps=speed)
        assert authority_ratio(cfg.vehicle) == 1.0
        assert design_gains(cfg) is cfg


@pytest.mark.parametrize("fin_factor", [0.25, 0.5])
def test_a_weaker_fin_slows_the_poles_by_the_fourth_root_of_its_authority(
    fin_factor: float,
) -> None:
    cfg = _vehicle(m_uu_delta_kg=DECLARED.vehicle.m_uu_delta_kg * fin_factor)
    designed = design_gains(cfg)
    scale = fin_factor**0.25  # 0.707 at 0.25x, 0.841 at 0.5x
    assert designed.surface.sliding_poles_per_s == pytest.approx(
        tuple(p * scale for p in DECLARED.surface.sliding_poles_per_s), rel=1e-12
    )
    # nothing else moves
    assert dataclasses.replace(designed, surface=cfg.surface) == cfg


def test_the_authority_is_fin_moment_over_total_pitch_inertia() -> None:
    v = DECLARED.vehicle
    heavier = _vehicle(iyy_kgm2=v.iyy_kgm2 + (v.iyy_kgm2 - v.m_qdot_kgm2))  # I - M_qdot x2
    assert authority_ratio(heavier.vehicle) == pytest.approx(0.5, rel=1e-12)
    assert derive(heavier).pole_scale == pytest.approx(0.5**0.25, rel=1e-12)


def test_a_stronger_fin_keeps_the_declared_poles() -> None:
    cfg = _vehicle(m_uu_delta_kg=DECLARED.vehicle.m_uu_delta_kg * 2.0)
    assert derive(cfg).authority_ratio == pytest.approx(2.0)
    assert design_gains(cfg) is cfg


def test_declared_gains_fly_the_declared_poles_on_any_vehicle() -> None:
    weak = dataclasses.replace(
        _vehicle(m_uu_delta_kg=DECLARED.vehicle.m_uu_delta_kg * 0.25), gains="declared"
    )
    assert design_gains(weak) is weak


def test_the_nps_auv2_preset_has_a_twelfth_of_remus_authority() -> None:
    nps = load(ROOT / "config" / "autopilot-nps-auv2.yaml").control
    d = derive(nps)
    # |M_uu_delta|/(Iyy - M_qdot): 3128.3/50022.3 against 6.15/8.33 (docs/control.md)
    assert d.authority_ratio == pytest.approx((3128.3 / 50022.3) / (6.15 / 8.33), rel=1e-9)
    assert d.authority_ratio == pytest.approx(0.0847, abs=5e-4)
    assert d.pole_scale == pytest.approx(0.5395, abs=5e-4)
    assert d.sliding_poles_per_s == pytest.approx(
        tuple(p * d.pole_scale for p in nps.surface.sliding_poles_per_s)
    )


@pytest.mark.parametrize("adaptive", [True, False])
def test_the_sliding_controllers_fly_the_designed_surface_also_after_a_reconfigure(
    adaptive: bool,
) -> None:
    weak = _vehicle(m_uu_delta_kg=DECLARED.vehicle.m_uu_delta_kg * 0.25)
    want = design_gains(weak).surface.sliding_poles_per_s
    ctrl = SlidingModeController(weak, adaptive=adaptive)
    assert ctrl.surface.cfg.sliding_poles_per_s == want
    g_model = ctrl.surface.gains(1.5, 0.05)
    ctrl.reconfigure(dataclasses.replace(weak, gains="declared"))
    assert ctrl.surface.cfg.sliding_poles_per_s == DECLARED.surface.sliding_poles_per_s
    g_declared = ctrl.surface.gains(1.5, 0.05)
    # the slower surface asks for less pitch per metre of depth error (g3/g2)
    assert abs(g_model[2] / g_model[1]) < abs(g_declared[2] / g_declared[1])
    ctrl.reconfigure(weak)
    assert ctrl.surface.cfg.sliding_poles_per_s == want
    assert all(math.isfinite(x) for x in ctrl.surface.gains(1.5, 0.05))
