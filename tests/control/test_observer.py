"""Pitch observer of the SMC (ObserverConfig.pitch_*): lag-free on the model, less noise."""

from __future__ import annotations

import math
import random

import numpy as np

from autopilot.control.config import ControlConfig
from autopilot.control.controllers import SlidingModeController
from autopilot.control.model import DiscreteModel, nominal_params, row_from_continuous
from autopilot.control.observer import StateObserver

T = 0.05
CFG = ControlConfig()
ROW = row_from_continuous(nominal_params(CFG.vehicle, 1.5), T)
MODEL = DiscreteModel(*ROW, T)
Q_NOISE = math.radians(0.3)
TH_NOISE = math.radians(0.1)


def simulate(seconds: float = 60.0, bias: float = 0.0, noise: bool = True, seed: int = 3):
    """The model's own pitch motion under a varying fin (plus an optional per-tick bias)."""
    rng = random.Random(seed)
    a11, a12, b1 = ROW
    q, th = 0.0, 0.0
    out = []
    for k in range(int(seconds / T)):
        u = 0.15 * math.sin(0.7 * k * T) + 0.1 * math.sin(2.3 * k * T)
        nq = rng.gauss(0.0, Q_NOISE) if noise else 0.0
        nth = rng.gauss(0.0, TH_NOISE) if noise else 0.0
        out.append((q, th, q + nq, th + nth, u))
        q_next = a11 * q + a12 * th + b1 * u + bias
        th += 0.5 * T * (q + q_next)
        q = q_next
    return out


def observe(data):
    ctl = SlidingModeController(CFG, adaptive=True)  # the observer setting of asmc
    est = []
    u_prev = 0.0
    for _q, _th, qm, thm, u in data:
        est.append(ctl.observer.pitch(qm, thm, MODEL, u_prev, T))
        u_prev = u
    return np.array(est), ctl


def test_pitch_observer_is_lag_free_on_noise_free_data_from_the_model() -> None:
    data = simulate(noise=False)
    est, _ = observe(data)
    truth = np.array([(d[0], d[1]) for d in data])
    assert np.max(np.abs(est - truth)) < 1e-12


def test_pitch_observer_cuts_the_noise_the_law_would_see() -> None:
    data = simulate()
    est, _ = observe(data)
    truth = np.array([(d[0], d[1]) for d in data])
    meas = np.array([(d[2], d[3]) for d in data])
    err_raw = (meas - truth)[100:]
    err_est = (est - truth)[100:]
    ratio_level = err_est.std(axis=0) / err_raw.std(axis=0)
    # tick-to-tick change of the error: what the elevator total variation sees
    ratio_step = np.diff(err_est, axis=0).std(axis=0) / np.diff(err_raw, axis=0).std(axis=0)
    print(f"\nq, theta error std ratio {ratio_level}; per-tick change ratio {ratio_step}")
    assert ratio_level[0] < 0.5 and ratio_level[1] < 0.6  # 0.38, 0.47
    assert ratio_step[0] < 0.25 and ratio_step[1] < 0.12  # 0.17, 0.075


def test_pitch_rate_bias_state_absorbs_a_constant_model_error() -> None:
    bias = T * 0.05  # 0.05 rad/s^2 of pitch acceleration the model does not have
    data = simulate(bias=bias, noise=False)
    est, ctl = observe(data)
    truth = np.array([d[0] for d in data])
    assert abs(ctl.observer.status().pitch_rate_bias - bias) < 1e-3 * bias
    assert np.max(np.abs(est[-200:, 0] - truth[-200:])) < 1e-6


def test_observer_reset_forgets_every_estimate() -> None:
    obs = StateObserver(CFG.observer, CFG.law.elevator_limit_rad, CFG.governor.sine_kinematics)
    fresh = obs.status()
    for _q, th, qm, thm, u in simulate(seconds=5.0, bias=T * 0.05):
        obs.pitch(qm, thm, MODEL, u, T)
        obs.depth(2.0 - th, 1.5, T)
        obs.theta_seen = th
    moved = obs.status()
    assert moved.pitch_rate_bias != 0.0 and math.isfinite(moved.z_hat_m) and moved.drift_mps != 0.0
    obs.reset()
    st = obs.status()
    assert math.isnan(st.q_hat_radps) and math.isnan(st.z_hat_m) and math.isnan(fresh.z_hat_m)
    assert (st.pitch_rate_bias, st.drift_mps, st.depth_jump) == (0.0, 0.0, False)


def test_depth_observer_reseeds_on_a_jump_beyond_the_gate_and_reports_it() -> None:
    obs = StateObserver(CFG.observer, CFG.law.elevator_limit_rad, CFG.governor.sine_kinematics)
    for _ in range(40):  # level at 5 m
        obs.depth(5.0, 1.5, T)
        obs.theta_seen = 0.0
    drift = obs.status().drift_mps
    jump = 5.0 + 2.0 * CFG.observer.jump_gate_m
    assert obs.depth(jump, 1.5, T) == jump  # the law sees the sample, not a filtered jump
    st = obs.status()
    assert st.depth_jump and st.z_hat_m == jump and st.drift_mps == drift  # not read as drift
    obs.depth(jump, 1.5, T)
    assert not obs.status().depth_jump
