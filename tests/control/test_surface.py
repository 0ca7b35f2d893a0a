"""Sliding surface: Ackermann design places the chosen sliding poles; the paper's G is unstable."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.model import (
    DiscreteModel,
    VehicleNominal,
    nominal_params,
    row_from_continuous,
)
from autopilot.control.surface import (
    PAPER_G,
    SurfaceStage,
    SurfaceStatus,
    continuous_sliding_roots,
    design_surface,
    design_surface_fast,
    discrete_poles,
    sliding_eigenvalues,
)

POLES_PER_S = (-1.5, -1.0, -0.5)


@pytest.mark.parametrize("tick_hz", [10.0, 20.0, 50.0])
@pytest.mark.parametrize("speed", [1.0, 1.5, 2.0])
def test_designed_surface_places_the_chosen_sliding_poles(tick_hz: float, speed: float) -> None:
    t = 1.0 / tick_hz
    z = discrete_poles(POLES_PER_S, t)
    g = design_surface(z, speed, t)
    row = row_from_continuous(nominal_params(VehicleNominal(), speed), t)
    eig = np.sort_complex(sliding_eigenvalues(g, row, speed, t))
    want = np.sort_complex(np.array([*z, 1.0], dtype=complex))
    assert np.allclose(eig, want, atol=1e-6)
    assert g[0] == 1.0


def test_closed_form_equals_the_generic_design() -> None:
    for t in (0.02, 0.05, 0.1):
        for u in (0.5, 1.5, 3.0):
            for poles in (POLES_PER_S, (-0.8, -0.3)):
                z = discrete_poles(poles, t)
                assert design_surface_fast(z, u, t) == pytest.approx(design_surface(z, u, t))


def test_surface_does_not_depend_on_the_estimated_first_row() -> None:
    z = discrete_poles(POLES_PER_S, 0.05)
    a = design_surface(z, 1.5, 0.05, a11=0.98, a12=-0.03)
    b = design_surface(z, 1.5, 0.05, a11=1.2, a12=0.5)
    assert a == pytest.approx(b)


def test_designed_surface_has_stable_signs_in_these_conventions() -> None:
    g = design_surface_fast(discrete_poles((-1.0, -0.5), 0.05), 1.5, 0.05)
    assert g[1] > 0.0 and g[2] < 0.0  # design §4: g2 > 0 and g3 < 0


def test_paper_surface_is_unstable_as_printed() -> None:
    roots = continuous_sliding_roots(PAPER_G, 1.5)
    assert max(r.real for r in roots) > 0.0
    slow = max(r.real for r in roots)
    assert slow == pytest.approx(1e-3, rel=0.05)  # time constant ~1000 s: hidden in 50 s
    t = 0.05
    row = row_from_continuous(nominal_params(VehicleNominal(), 1.5), t)
    eig = sliding_eigenvalues(PAPER_G, row, 1.5, t)
    outside = [e for e in eig if abs(e) > 1.0 + 1e-9]
    assert len(outside) == 1
    assert math.log(abs(outside[0])) / t == pytest.approx(slow, rel=0.05)


def _stage(**surface: object) -> SurfaceStage:
    cfg = ControlConfig()
    sc = dataclasses.replace(cfg.surface, **surface)
    return SurfaceStage(sc, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics)


def _wind_up(stage: SurfaceStage, ticks: int = 20) -> tuple[float, ...]:
    """A small steady depth error on the nominal model: the integral runs."""
    g = stage.gains(1.5, 0.05)
    model = DiscreteModel(*row_from_continuous(nominal_params(VehicleNominal(), 1.5), 0.05), 0.05)
    for _ in range(ticks):
        stage.integrate(g, model, 0.2, stage.xi, 0.0, False, 0.0, 0.0)
    return g


def test_surface_stage_reset_forgets_the_integral_and_the_design() -> None:
    stage = _stage()
    assert stage.status() == SurfaceStatus(g=PAPER_G, integral=0.0)
    g = _wind_up(stage)
    st = stage.status()
    assert len(g) == 4 and st.g == g and st.integral == pytest.approx(20 * 0.05 * 0.2)
    stage.reset()
    assert stage.status() == SurfaceStatus(g=PAPER_G, integral=0.0)


def test_surface_integral_is_kept_live_only_while_the_new_surface_has_one() -> None:
    stage = _stage()
    _wind_up(stage)
    xi = stage.xi
    cfg = ControlConfig()
    limit, sine = cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
    stage.reconfigure(dataclasses.replace(cfg.surface, integral_zone_m=3.0), limit, sine)
    assert stage.xi == xi  # a gain change keeps what the integral holds
    stage.reconfigure(dataclasses.replace(cfg.surface, design="paper"), limit, sine)
    assert stage.xi == 0.0 and not stage.uses_integral
    assert stage.gains(1.5, 0.05) == PAPER_G
