"""REMUS 100 plant physics: linearization, signs, hydrostatics, currents, fin, RK4 order."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitl.plant import Plant, derivatives, make_coefficients
from sitl.vehicle_config import PlantConfig

NOMINAL = PlantConfig()
NEUTRAL = dataclasses.replace(NOMINAL, buoyancy_n=NOMINAL.weight_n)  # B = W


def _analytic_a(cfg: PlantConfig, u: float) -> np.ndarray:
    """A of x = [w, q, z, theta] from the linearized equations, written independently."""
    m = cfg.mass_kg
    mass = np.array(
        [
            [m - cfg.z_wdot_kg, -cfg.z_qdot_kg_m_per_radian],
            [-cfg.m_wdot_kg_m, cfg.iyy_kg_m2 - cfg.m_qdot_kg_m2_per_radian],
        ]
    )
    forces = np.array(
        [
            [cfg.z_uw_kg_per_m * u, (cfg.z_uq_kg_per_radian + m) * u, 0.0, 0.0],
            [cfg.m_uw_kg * u, cfg.m_uq_kg_m_per_radian * u, 0.0, -cfg.zg_m * cfg.weight_n],
        ]
    )
    a = np.zeros((4, 4))
    a[0:2, :] = np.linalg.solve(mass, forces)
    a[2, :] = [1.0, 0.0, 0.0, -u]  # z_dot = w - u theta
    a[3, :] = [0.0, 1.0, 0.0, 0.0]  # theta_dot = q
    return a


def _numeric_a(cfg: PlantConfig, u: float, eps: float = 1e-8) -> np.ndarray:
    """Central finite differences of the nonlinear derivative about the level trim.

    The quadratic drag x|x| contributes exactly eps to a central difference, hence a tiny eps.
    """
    k = make_coefficients(cfg, u)
    a = np.zeros((4, 4))
    for j in range(4):
        xp = [0.0, 0.0, 0.0, 0.0]
        xm = [0.0, 0.0, 0.0, 0.0]
        xp[j] += eps
        xm[j] -= eps
        fp = derivatives(k, *xp, fin=0.0)[:4]
        fm = derivatives(k, *xm, fin=0.0)[:4]
        a[:, j] = (np.array(fp) - np.array(fm)) / (2.0 * eps)
    return a


def test_numerical_linearization_matches_analytic_at_1p5_mps_neutral_buoyancy() -> None:
    a_num = _numeric_a(NEUTRAL, 1.5)
    a_ana = _analytic_a(NEUTRAL, 1.5)
    np.testing.assert_allclose(a_num, a_ana, rtol=1e-6, atol=1e-6)


def test_linearized_eigenvalues_are_those_of_prestero_remus_at_1p5_mps() -> None:
    eig = np.linalg.eigvals(_numeric_a(NEUTRAL, 1.5))
    eig = sorted(eig, key=lambda e: (e.real, e.imag))
    expected = [-2.116, 0.0, 0.419 - 0.206j, 0.419 + 0.206j]
    for got, want in zip(eig, expected, strict=True):
        assert abs(got - want) < 2e-3, (eig, expected)


def test_level_trim_is_an_equilibrium_only_with_neutral_buoyancy() -> None:
    k = make_coefficients(NEUTRAL, 1.5)
    assert max(abs(v) for v in derivatives(k, 0.0, 0.0, 5.0, 0.0, 0.0)[:4]) == 0.0
    k_buoyant = make_coefficients(NOMINAL, 1.5)  # B - W = +2 N
    w_dot = derivatives(k_buoyant, 0.0, 0.0, 5.0, 0.0, 0.0)[0]
    assert w_dot < 0.0  # pushed up (w is down positive)


def test_net_buoyancy_accelerates_up_by_force_over_effective_mass_at_rest() -> None:
    k = make_coefficients(NOMINAL, 0.0)
    w_dot = derivatives(k, 0.0, 0.0, 5.0, 0.0, 0.0)[0]
    expected = -2.0 * k.i11  # i11 = (Iyy - M_qdot)/det of the added-mass matrix
    assert w_dot == pytest.approx(expected)
    assert -2.0 / (NOMINAL.mass_kg - NOMINAL.z_wdot_kg) == pytest.approx(w_dot, rel=0.01)
    plant = Plant(dataclasses.replace(NOMINAL, speed_mps=0.0, initial_depth_m=5.0))
    plant.step(0.01, 200)
    assert plant.z_m < 5.0 - 0.02  # it rises


def test_restoring_moment_returns_pitch_toward_level() -> None:
    k = make_coefficients(NEUTRAL, 0.0)
    theta0 = math.radians(10.0)
    q_dot_up = derivatives(k, 0.0, 0.0, 5.0, theta0, 0.0)[1]
    q_dot_down = derivatives(k, 0.0, 0.0, 5.0, -theta0, 0.0)[1]
    assert q_dot_up < 0.0 < q_dot_down
    expected = -NEUTRAL.zg_m * NEUTRAL.weight_n * math.sin(theta0) * k.i22
    assert q_dot_up == pytest.approx(expected)


def _run_fin(fin_rad: float, seconds: float) -> Plant:
    plant = Plant(dataclasses.replace(NEUTRAL, initial_depth_m=5.0))
    plant.command_fin(fin_rad)
    plant.step(0.005, round(seconds / 0.005))
    return plant


def test_positive_stern_plane_pitches_nose_down_and_increases_depth_at_speed() -> None:
    fin = math.radians(5.0)
    early = _run_fin(fin, 0.5)
    assert early.q_radps < 0.0 and early.theta_rad < 0.0
    down, level, up = _run_fin(fin, 4.0), _run_fin(0.0, 4.0), _run_fin(-fin, 4.0)
    assert level.z_m == pytest.approx(5.0)
    assert down.z_m > 5.0 + 0.3  # dives
    assert up.z_m < 5.0 - 0.3  # climbs
    assert down.theta_rad < 0.0 < up.theta_rad


def test_stern_plane_initial_moment_is_m_uu_delta_u_squared() -> None:
    k = make_coefficients(NEUTRAL, 1.5)
    fin = 0.1
    q_dot = derivatives(k, 0.0, 0.0, 0.0, 0.0, fin)[1]
    z_force = NEUTRAL.z_uu_delta_kg_per_m_radian * 1.5**2 * fin
    m_moment = NEUTRAL.m_uu_delta_kg_per_radian * 1.5**2 * fin
    assert q_dot == pytest.approx(k.i21 * z_force + k.i22 * m_moment)
    assert q_dot < 0.0


def test_vertical_current_adds_to_depth_rate_and_horizontal_current_only_moves_x() -> None:
    still = make_coefficients(NEUTRAL, 1.5)
    cur = make_coefficients(NEUTRAL, 1.5, current_vertical_mps=0.1, current_horizontal_mps=0.5)
    state = (0.05, 0.02, 5.0, 0.1, 0.03)
    d0, d1 = derivatives(still, *state), derivatives(cur, *state)
    assert d1[2] - d0[2] == pytest.approx(0.1)
    assert d1[4] - d0[4] == pytest.approx(0.5)
    assert d1[:2] == d0[:2]  # forces act on the water-relative velocity


def test_ground_speed_reference_lowers_water_speed_in_a_head_current() -> None:
    cfg = dataclasses.replace(NEUTRAL, speed_reference="ground")
    k = make_coefficients(cfg, 1.5, current_horizontal_mps=-0.3)
    assert k.u_mps == pytest.approx(1.8)  # head current: more water speed to hold 1.5 over ground
    k_water = make_coefficients(NEUTRAL, 1.5, current_horizontal_mps=-0.3)
    assert k_water.u_mps == pytest.approx(1.5)


def test_coefficient_scale_multiplies_hydrodynamics_not_rigid_body() -> None:
    k1 = make_coefficients(NEUTRAL, 1.5)
    k2 = make_coefficients(NEUTRAL, 1.5, scale=1.25)
    iyy_eff = NEUTRAL.iyy_kg_m2 - 1.25 * NEUTRAL.m_qdot_kg_m2_per_radian
    assert k2.beta == pytest.approx(NEUTRAL.m_uu_delta_kg_per_radian * 1.25 * 1.5**2 / iyy_eff)
    assert k2.alpha_q == pytest.approx(NEUTRAL.m_uq_kg_m_per_radian * 1.25 * 1.5 / iyy_eff)
    assert k2.alpha_th == pytest.approx(-NEUTRAL.weight_n * NEUTRAL.zg_m / iyy_eff)
    assert k2.m_theta == k1.m_theta and k2.z_qq == k1.z_qq  # hydrostatics and m zG unchanged
    assert k2.z_ww == pytest.approx(1.25 * k1.z_ww)


def test_fin_follows_first_order_lag_and_is_clamped_to_limit() -> None:
    plant = Plant(NEUTRAL)
    plant.command_fin(math.radians(10.0))
    plant.step(0.005, 20)  # one time constant (0.1 s)
    assert plant.fin_rad == pytest.approx(math.radians(10.0) * (1.0 - math.exp(-1.0)), rel=1e-9)
    assert plant.command_fin(math.radians(35.0)) == pytest.approx(math.radians(20.0))
    assert plant.command_fin(-1.0) == pytest.approx(-math.radians(20.0))
    plant.step(0.005, 400)
    assert plant.fin_rad == pytest.approx(-math.radians(20.0), abs=1e-9)


def test_inlined_rk4_step_equals_rk4_of_the_reference_derivative() -> None:
    cfg = dataclasses.replace(NOMINAL, initial_depth_m=3.0, initial_heave_mps=0.2)
    plant = Plant(cfg)
    plant.set_operating_point(current_vertical_mps=0.1, current_horizontal_mps=0.2)
    plant.theta_rad, plant.q_radps, plant.fin_rad = 0.1, -0.05, 0.02
    plant.command_fin(0.15)
    h = 0.005
    k = plant.k
    x0 = [plant.w_mps, plant.q_radps, plant.z_m, plant.theta_rad, plant.x_m]
    e_half, e_full = plant.fin_decay(h)
    fins = [0.15 + (0.02 - 0.15) * e for e in (1.0, e_half, e_half, e_full)]

    def f(x: list[float], fin: float) -> list[float]:
        w_dot, q_dot, z_dot, th_dot, x_dot = derivatives(k, x[0], x[1], x[2], x[3], fin)
        return [w_dot, q_dot, z_dot, th_dot, x_dot]

    k1 = f(x0, fins[0])
    k2 = f([a + 0.5 * h * b for a, b in zip(x0, k1, strict=True)], fins[1])
    k3 = f([a + 0.5 * h * b for a, b in zip(x0, k2, strict=True)], fins[2])
    k4 = f([a + h * b for a, b in zip(x0, k3, strict=True)], fins[3])
    want = [
        a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        for a, b1, b2, b3, b4 in zip(x0, k1, k2, k3, k4, strict=True)
    ]
    plant.step(h)
    got = [plant.w_mps, plant.q_radps, plant.z_m, plant.theta_rad, plant.x_m]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def test_rk4_error_shrinks_about_16x_when_the_step_halves() -> None:
    # w and q stay positive over the window, so the |.| drag terms are smooth there
    # (a sign change of w or q costs RK4 its 4th order at that step).
    cfg = dataclasses.replace(
        NOMINAL,
        initial_depth_m=5.0,
        initial_heave_mps=0.3,
        initial_pitch_rate_radps=0.2,
        initial_pitch_rad=0.1,
    )

    def run(h: float, seconds: float = 2.0) -> np.ndarray:
        plant = Plant(cfg)
        plant.command_fin(-0.2)
        plant.step(h, round(seconds / h))
        assert plant.w_mps > 0.0 and plant.q_radps > 0.0
        return np.array([plant.w_mps, plant.q_radps, plant.z_m, plant.theta_rad, plant.x_m])

    ref = run(2.0 / 6400)
    err_coarse = np.max(np.abs(run(0.02) - ref))
    err_fine = np.max(np.abs(run(0.01) - ref))
    ratio = err_coarse / err_fine
    assert 13.0 < ratio < 19.5, ratio
