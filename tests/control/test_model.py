"""Model: design §4 discretisation and the conversions to/from the paper's [a1, a2, b]."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.model import (
    ContinuousParams,
    DiscreteModel,
    VehicleNominal,
    continuous_from_row,
    model_speed,
    nominal_params,
    paper_from_continuous,
    paper_from_row,
    row_from_continuous,
    row_from_paper,
    state_matrices,
)


def test_nominal_remus_coefficients_at_cruise_speed() -> None:
    p = nominal_params(VehicleNominal(), 1.5)
    inertia = 3.45 + 4.88
    assert p.alpha_q == pytest.approx(-2.0 * 1.5 / inertia)
    assert p.alpha_th == pytest.approx(-299.0 * 0.0196 / inertia)
    assert p.beta == pytest.approx(-6.15 * 1.5**2 / inertia)
    assert p.beta < 0.0  # positive stern plane pitches the nose down


@pytest.mark.parametrize("dt", [0.02, 0.05, 0.1])
def test_model_parameter_conversions_round_trip(dt: float) -> None:
    p = ContinuousParams(-0.36, -0.70, -1.66)
    row = row_from_continuous(p, dt)
    abc = paper_from_row(row, dt)
    assert row_from_paper(abc, dt) == pytest.approx(row)
    back = continuous_from_row(row, dt)
    assert (back.alpha_q, back.alpha_th, back.beta) == pytest.approx((-0.36, -0.70, -1.66))
    a1, a2, b = paper_from_continuous(p, dt)
    assert a1 == pytest.approx(-(2.0 + dt * p.alpha_q))
    assert a2 == pytest.approx(1.0 + dt * p.alpha_q - dt * dt * p.alpha_th)
    assert b == pytest.approx(dt * dt * p.beta)


def test_pitch_io_model_equals_the_state_model() -> None:
    """theta(k+2) = -a1 theta(k+1) - a2 theta(k) + b u(k) reproduces x(k+1) = A x + B u."""
    dt = 0.05
    p = ContinuousParams(-0.36, -0.70, -1.66)
    row = row_from_continuous(p, dt)
    a, b = state_matrices(row, 1.5, dt)
    a1, a2, bb = paper_from_row(row, dt)
    rng = np.random.default_rng(1)
    x = np.array([0.01, 0.02, 3.0])
    thetas, us = [x[1]], []
    for _ in range(50):
        u = float(rng.normal(0.0, 0.1))
        us.append(u)
        x = np.array(a) @ x + np.array(b) * u
        thetas.append(x[1])
    for k in range(len(thetas) - 2):
        pred = -a1 * thetas[k + 1] - a2 * thetas[k] + bb * us[k]
        assert pred == pytest.approx(thetas[k + 2], abs=1e-12)


def test_state_matrices_have_the_corrected_form() -> None:
    a, b = state_matrices((0.98, -0.035, -0.083), 1.5, 0.05)
    assert np.allclose(a, [[0.98, -0.035, 0.0], [0.05, 1.0, 0.0], [0.0, -0.075, 1.0]])
    assert b == [-0.083, 0.0, 0.0]


def test_model_speed_is_clamped_and_finite() -> None:
    v = VehicleNominal()
    assert model_speed(v, math.nan) == v.nominal_speed_mps
    assert model_speed(v, 0.0) == v.min_speed_mps
    assert model_speed(v, 99.0) == v.max_speed_mps
    assert model_speed(v, 1.7) == 1.7


def test_discrete_model_converts_with_its_own_period() -> None:
    p = nominal_params(VehicleNominal(), 1.5)
    m20 = DiscreteModel.from_continuous(p, 0.05)
    assert m20.row == row_from_continuous(p, 0.05) and m20.dt_s == 0.05
    assert m20.paper() == paper_from_row(m20.row, 0.05)
    # another period: the same continuous model, a different row (the period travels with it)
    m50 = m20.resampled(0.02)
    assert m50.dt_s == 0.02
    assert m50.row == pytest.approx(row_from_continuous(p, 0.02), rel=1e-12)
    assert m50.continuous().beta == pytest.approx(p.beta, rel=1e-12)
    assert m50.paper() != pytest.approx(m20.paper(), rel=1e-3)


def test_no_speed_source_means_the_nominal_speed() -> None:
    v = VehicleNominal()
    assert model_speed(v, None) == v.nominal_speed_mps
