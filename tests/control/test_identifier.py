"""Identifier: dead-zone RLS with forgetting (paper eqs. 25-29) and its guards."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from autopilot.control.identifier import RlsIdentifier
from autopilot.control.model import (
    ContinuousParams,
    paper_from_row,
    row_from_continuous,
)

T = 0.05
TRUE = ContinuousParams(alpha_q=-0.36, alpha_th=-0.70, beta=-1.66)  # REMUS at 1.5 m/s


def simulate(params: ContinuousParams, n: int, seed: int, noise: float = 0.003, excite=True):
    """Pitch-plane data from the known discrete model, equation-error noise on q."""
    rng = random.Random(seed)
    a11, a12, b1 = row_from_continuous(params, T)
    q, th, u = 0.0, 0.0, 0.0
    rows = []
    for k in range(n):
        if excite and k % 20 == 0:
            u = rng.choice((-0.1, 0.1))
        if not excite:
            u = 0.0
        q_next = a11 * q + a12 * th + b1 * u + rng.gauss(0.0, noise)
        rows.append(((q, th, u), q_next))
        th = th + T * q
        q = q_next
    return rows


def make(prior, **kw) -> RlsIdentifier:
    args = dict(forgetting=1.0, dead_zone=0.0, p0=0.1, trace_max=1.0, b_sign=-1.0, b_min=T * 0.2)
    args.update(kw)
    return RlsIdentifier(prior, **args)


def test_converges_within_two_percent_on_a_known_noisy_model() -> None:
    prior = row_from_continuous(ContinuousParams(-0.2, -0.4, -1.0), T)  # 40 % off
    # 300 s memory; p0 large so that the (wrong) prior does not regularise the estimate
    ident = make(prior, forgetting=math.exp(-T / 300.0), p0=100.0, trace_max=1e3)
    for phi, y in simulate(TRUE, 4000, seed=1):  # 200 s of PRBS fin, 3 mrad/s noise
        ident.update(phi, y)
    est = paper_from_row(tuple(ident.p), T)
    true = paper_from_row(row_from_continuous(TRUE, T), T)
    for e, t in zip(est, true, strict=True):
        assert abs(e - t) <= 0.02 * abs(t), (est, true)
    row_true = row_from_continuous(TRUE, T)
    for e, t in zip(ident.p, row_true, strict=True):
        assert abs(e - t) <= 0.02 * abs(t)


def test_dead_zone_stops_updates_under_the_noise_floor() -> None:
    prior = row_from_continuous(TRUE, T)
    ident = make(prior, dead_zone=0.01)
    for phi, y in simulate(TRUE, 2000, seed=2, noise=0.002):  # |eps| < 5 sigma < g
        assert ident.update(phi, y) is False
    assert ident.updates == 0
    assert tuple(ident.p) == prior
    assert ident.trace() == pytest.approx(3 * 0.1)


def test_trace_of_p_stays_bounded_through_ten_minutes_without_excitation() -> None:
    prior = row_from_continuous(TRUE, T)
    ident = make(prior, forgetting=0.99, dead_zone=0.0, trace_max=1.0)
    rng = random.Random(3)
    peak = 0.0
    for _ in range(int(600 / T)):  # 10 min at 20 Hz, vehicle level, fin still
        phi = (rng.gauss(0.0, 1e-4), 0.0, 0.0)
        ident.update(phi, rng.gauss(0.0, 1e-4))
        peak = max(peak, ident.trace())
    assert peak <= 1.0 + 1e-12
    assert all(math.isfinite(v) for v in ident.p)
    assert abs(ident.p[2]) >= T * 0.2  # |B1| floor held
    # without the bound rho = 0.99 alone would give trace ~ 0.1 * 0.99**-12000 (overflow)


def test_a_25_percent_jump_is_re_tracked() -> None:
    ident = make(row_from_continuous(TRUE, T), forgetting=math.exp(-T / 5.0))
    for phi, y in simulate(TRUE, 1000, seed=4, noise=0.001):
        ident.update(phi, y)
    jumped = ContinuousParams(TRUE.alpha_q * 1.25, TRUE.alpha_th * 1.25, TRUE.beta * 1.25)
    for phi, y in simulate(jumped, 600, seed=5, noise=0.001):  # 30 s after the jump
        ident.update(phi, y)
    est = paper_from_row(tuple(ident.p), T)
    true = paper_from_row(row_from_continuous(jumped, T), T)
    old = paper_from_row(row_from_continuous(TRUE, T), T)
    assert abs(est[2] - true[2]) <= 0.03 * abs(true[2])
    assert abs(est[2] - true[2]) < 0.2 * abs(old[2] - true[2])
    for e, t in zip(est[:2], true[:2], strict=True):
        assert abs(e - t) <= 0.002


def test_non_finite_data_is_rejected_and_the_estimate_kept() -> None:
    prior = row_from_continuous(TRUE, T)
    ident = make(prior)
    for phi, y in (
        ((math.nan, 0.0, 0.0), 0.1),
        ((0.0, 0.0, 0.1), math.inf),
        ((1e300, 1e300, 1e300), 1e300),
    ):
        assert ident.update(phi, y) is False
    assert ident.rejected == 3
    assert tuple(ident.p) == prior


def test_sign_and_floor_of_b_are_kept() -> None:
    wrong = ContinuousParams(TRUE.alpha_q, TRUE.alpha_th, +1.66)  # data says b > 0
    ident = make(row_from_continuous(TRUE, T), b_min=T * 0.3)
    for phi, y in simulate(wrong, 1000, seed=6):
        ident.update(phi, y)
    assert ident.p[2] <= -T * 0.3 + 1e-15
    assert ident.b_clamped


def test_reset_returns_to_the_prior() -> None:
    prior = row_from_continuous(TRUE, T)
    ident = make(prior)
    for phi, y in simulate(ContinuousParams(-1.0, -2.0, -3.0), 200, seed=7):
        ident.update(phi, y)
    assert tuple(ident.p) != prior
    ident.reset()
    assert tuple(ident.p) == prior and ident.updates == 0 and ident.trace() == pytest.approx(0.3)


def condition_numbers(tick_hz: float) -> tuple[float, float]:
    """cond(Phi^T Phi) of the pitch-rate regression and of the paper's pitch regression."""
    global T
    saved, T = T, 1.0 / tick_hz
    try:
        data = simulate(TRUE, int(60 * tick_hz), seed=8)
    finally:
        T = saved
    phi_q = np.array([phi for phi, _ in data])
    th = phi_q[:, 1]
    u = phi_q[:, 2]
    phi_th = np.column_stack([-th[1:-1], -th[:-2], u[:-2]])
    return float(np.linalg.cond(phi_q.T @ phi_q)), float(np.linalg.cond(phi_th.T @ phi_th))


@pytest.mark.parametrize("tick_hz", [10.0, 20.0, 50.0])
def test_pitch_rate_regression_is_far_better_conditioned_than_the_papers(tick_hz: float) -> None:
    cond_q, cond_theta = condition_numbers(tick_hz)
    print(f"{tick_hz:.0f} Hz: cond pitch-rate {cond_q:.3g}, pitch (paper) {cond_theta:.3g}")
    assert cond_theta > 50.0 * cond_q


def test_controller_can_restart_its_identifier_alone() -> None:
    from autopilot.control.config import ControlConfig
    from autopilot.control.factory import make_controller
    from autopilot.control.types import Measurement
    from auv_common.settings import replace_path

    # integrate whatever the reference pitch rate (the reference is still moving here)
    cfg = replace_path(ControlConfig(), "surface.integral_max_ref_pitch_rate_radps", 10.0, "test")
    ctl = make_controller(cfg, "asmc")
    rng = random.Random(9)
    # a 0.2 m error: the surface's pitch demand stays inside the limit, so the integral runs
    # (a 1 m error held with the vehicle level would clamp the demand and freeze it)
    for _ in range(100):
        m = Measurement(5.0, 0.0, rng.gauss(0, 0.05), rng.gauss(0, 0.1), 1.5)
        ctl.step(m, 5.2, T)
    assert ctl.identifier.updates > 0
    xi = ctl.surface.xi
    ctl.reset_identifier()
    ctl.step(Measurement(5.0, 0.0, 0.0, 0.0, 1.5), 5.2, T)
    assert ctl.identifier.updates == 0 and ctl.governor.started and ctl.surface.xi != 0.0
    assert abs(ctl.surface.xi - xi) < 0.01
