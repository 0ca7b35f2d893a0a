"""The batch fit recovers known pitch-plane coefficients from synthetic noisy dives, with
95 % intervals that contain them, and refuses data that cannot determine them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.identifier import fin_lag_weights, fin_mean_step
from autopilot.identify import fit as F

DT, TAU = 0.05, 0.1
TRUE = {"c_q": -0.8, "c_th": -0.7, "c_d": -0.55, "c_w": 0.6}
BIAS = -0.02
CURRENT = 0.1


def _dive(speed: float, n: int, seed: int, heave: bool, depth_noise_m: float = 0.02) -> F.Segment:
    """The discrete model the fit assumes, with a stabilising pitch feedback, a random
    fin excitation, a fin lag and sensor noise; heave has dynamics of its own."""
    rng = np.random.default_rng(seed)
    decay, share = fin_lag_weights(DT, TAU)
    q = th = w = 0.0
    z = 5.0
    f = math.nan
    excite = 0.0
    rows = []
    applied = 0.0
    for k in range(n):
        if k % 20 == 0:
            excite = rng.choice([-1.0, 1.0]) * math.radians(4.0)
        rows.append((k * DT, z, th, q, applied, speed))
        cmd = excite + 1.5 * th + 0.8 * q  # nose-up pitch -> positive (nose-down) fin
        f, fbar = fin_mean_step(f, cmd, decay, share)
        qdot = (TRUE["c_q"] * speed * q + TRUE["c_th"] * th + TRUE["c_d"] * speed**2 * fbar
                + BIAS + (TRUE["c_w"] * speed * w if heave else 0.0))  # fmt: skip
        wdot = -1.5 * w + 0.4 * speed * q + 0.8 * speed**2 * fbar
        zdot = w * math.cos(th) - speed * math.sin(th) + CURRENT
        q, th, w, z = q + DT * qdot, th + DT * q, w + DT * wdot, z + DT * zdot
        applied = cmd
    a = np.asarray(rows)
    return F.Segment(
        t_s=a[:, 0],
        depth_m=a[:, 1] + rng.normal(0.0, depth_noise_m, n),
        pitch_rad=a[:, 2] + rng.normal(0.0, math.radians(0.1), n),
        pitch_rate_radps=a[:, 3] + rng.normal(0.0, math.radians(0.3), n),
        elevator_applied_rad=a[:, 4],
        speed_mps=a[:, 5],
    )


def _inside(fit: F.PitchFit, name: str, truth: float) -> bool:
    return abs(fit.value(name) - truth) <= fit.half_width95(name)


def test_paper_structure_recovers_its_coefficients_within_the_95_percent_intervals() -> None:
    segs = [_dive(1.5, 1200, s, heave=False) for s in range(3)]
    fit = F.fit_pitch(segs, "paper", DT, TAU)
    for name in ("c_q", "c_th", "c_d"):
        assert _inside(fit, name, TRUE[name]), (name, fit.value(name), fit.half_width95(name))
        assert fit.half_width95(name) < 0.1 * abs(TRUE[name])
    assert fit.value("d0") == pytest.approx(BIAS, abs=3 * fit.half_width95("d0") + 1e-3)
    aq, _ath, beta = fit.continuous(1.5)
    assert beta == pytest.approx(TRUE["c_d"] * 2.25, rel=0.05)
    assert aq == pytest.approx(TRUE["c_q"] * 1.5, rel=0.1)


def test_heave_structure_recovers_the_munk_term_the_paper_structure_cannot() -> None:
    """With a 2 mm depth sensor; at 2 cm the kinematic heave's noise biases c_w low
    (errors in variables: docs/identify.md)."""
    segs = [_dive(1.2, 1500, s, heave=True, depth_noise_m=0.002) for s in range(3)]
    heave = F.fit_pitch(segs, "heave", DT, TAU)
    paper = F.fit_pitch(segs, "paper", DT, TAU)
    assert heave.value("c_w") == pytest.approx(TRUE["c_w"], rel=0.2)
    assert heave.value("c_d") == pytest.approx(TRUE["c_d"], rel=0.1)
    # the heave term explains what the paper structure leaves in its residual
    assert heave.residual_rms < paper.residual_rms
    held = [_dive(1.2, 600, 9, heave=True, depth_noise_m=0.002)]
    assert F.prediction_error_rad(heave, held, TAU) < F.prediction_error_rad(paper, held, TAU)


def test_two_speeds_fit_one_set_of_speed_scaled_coefficients() -> None:
    segs = [_dive(1.0, 1200, 1, heave=False), _dive(1.8, 1200, 2, heave=False)]
    fit = F.fit_pitch(segs, "paper", DT, TAU)
    assert fit.speeds_mps == (1.0, 1.8)
    assert fit.names[-2:] == ("d0", "d1")
    for name in ("c_q", "c_th", "c_d"):
        assert _inside(fit, name, TRUE[name]), name


def test_held_out_prediction_error_is_small_for_the_true_structure() -> None:
    fit = F.fit_pitch([_dive(1.5, 1200, 4, heave=False)], "paper", DT, TAU)
    err = F.prediction_error_rad(fit, [_dive(1.5, 600, 5, heave=False)], TAU)
    assert err < math.radians(0.5)


def test_a_fin_that_never_moves_is_refused_with_the_reason() -> None:
    n = 400
    seg = F.Segment(
        t_s=np.arange(n) * DT, depth_m=np.full(n, 5.0), pitch_rad=np.zeros(n),
        pitch_rate_radps=np.zeros(n), elevator_applied_rad=np.zeros(n),
        speed_mps=np.full(n, 1.5),
    )  # fmt: skip
    with pytest.raises(ValueError, match="not independent"):
        F.fit_pitch([seg], "paper", DT, TAU)


def test_unknown_structure_and_ragged_columns_are_named() -> None:
    seg = _dive(1.5, 100, 0, heave=False)
    with pytest.raises(ValueError, match="unknown model structure 'x'"):
        F.fit_pitch([seg], "x", DT, TAU)
    with pytest.raises(ValueError, match="depth_m"):
        F.Segment(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_vehicle_coefficients_scale_the_ratios_by_the_configured_inertia() -> None:
    fit = F.fit_pitch([_dive(1.5, 1200, 6, heave=False)], "paper", DT, TAU)
    c = F.vehicle_coefficients(fit, inertia_kgm2=8.33, weight_n=299.0)
    assert c["m_uu_delta_kg"][0] == pytest.approx(fit.value("c_d") * 8.33)
    assert c["m_uq_kgm"][0] == pytest.approx(fit.value("c_q") * 8.33)
    assert c["zg_m"][0] == pytest.approx(-fit.value("c_th") * 8.33 / 299.0)
    assert c["zg_m"][1] == pytest.approx(fit.half_width95("c_th") * 8.33 / 299.0)
