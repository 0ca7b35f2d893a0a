"""Sliding-mode law: finite reaching of the boundary layer, clamp, safe output on bad input."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random

import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.law import LawConfig, sliding_law
from autopilot.control.model import VehicleNominal, nominal_params, row_from_continuous
from autopilot.control.surface import design_surface_fast, discrete_poles
from autopilot.control.types import Measurement
from auv_common.settings import ConfigError, build, replace_path

T = 0.05
U0 = 1.5
K = 0.04
DELTA = 0.16


def run_nominal(x0, steps: int, plant_scale: float = 1.0):
    """The law on the nominal discrete model (optionally a scaled plant); returns s history."""
    row = row_from_continuous(nominal_params(VehicleNominal(), U0), T)
    g = design_surface_fast(discrete_poles((-1.5, -1.0, -0.5), T), U0, T)
    pa11 = 1.0 + (row[0] - 1.0) * plant_scale
    pa12, pb1 = row[1] * plant_scale, row[2] * plant_scale
    q, th, z, xi = x0
    r = (0.0, 0.0, 10.0)
    ss, us = [], []
    for _ in range(steps):
        res = sliding_law(g, (*row, 0.0), U0, T, (q, th, z, xi), r, r, K, DELTA)
        assert res is not None
        u, s, _, _ = res
        ss.append(s)
        us.append(u)
        q, th, z, xi = (
            pa11 * q + pa12 * th + pb1 * u,
            th + T * q,
            z - U0 * T * th,
            xi + T * (z - 10.0),
        )
    return ss, us


def test_s_reaches_the_boundary_layer_in_finite_steps_and_stays_on_the_nominal_model() -> None:
    ss, us = run_nominal((0.0, 0.0, 10.2, 0.0), 600)  # 0.2 m below the target
    s0 = abs(ss[0])
    assert s0 > DELTA
    bound = math.ceil((s0 - DELTA) / K)
    k_in = next(k for k, s in enumerate(ss) if abs(s) <= DELTA)
    assert k_in <= bound
    assert all(abs(s) <= DELTA + 1e-12 for s in ss[k_in:])
    # outside the layer each tick removes exactly K; inside, s(k+1) = (1 - K/Delta) s(k)
    for a, b in itertools.pairwise(ss[: k_in + 1]):
        assert abs(a) - abs(b) == pytest.approx(K, abs=1e-9)
    for a, b in itertools.pairwise(ss[k_in:]):
        assert b == pytest.approx((1.0 - K / DELTA) * a, abs=1e-12)
    # The law itself is unclamped here (a linear model): K/|G^T B| = 0.04/0.083 rad per tick
    # exceeds the 20 deg fin, so on the vehicle the clamp stretches the reaching phase.
    assert max(abs(u) for u in us) == pytest.approx(K / abs(0.05 * -1.6614), rel=0.2)


def test_s_stays_in_the_layer_with_a_20_percent_model_error() -> None:
    ss, _ = run_nominal((0.0, 0.0, 10.4, 0.0), 1200, plant_scale=1.2)
    k_in = next(k for k, s in enumerate(ss) if abs(s) <= DELTA)
    assert all(abs(s) <= DELTA for s in ss[k_in:])
    assert abs(ss[-1]) < 1e-3


def test_switching_ratio_outside_zero_to_two_is_refused_at_load() -> None:
    with pytest.raises(ConfigError, match=r"must be in \(0, 2\)"):
        build(
            ControlConfig,
            {"law": {"switching_gain_radps": 0.5, "boundary_layer_radps": 0.2}},
            "c.yaml",
        )
    with pytest.raises(ConfigError, match=r"must be in \(0, 2\)"):
        replace_path(ControlConfig(), "law.switching_gain_radps", 0.6)  # 0.6/0.28 = 2.14
    assert LawConfig(switching_gain_radps=0.3, boundary_layer_radps=0.16)  # 1.875 is allowed


def meas(**kw) -> Measurement:
    base = dict(
        depth_m=5.0, pitch_rad=0.0, pitch_rate_radps=0.0, elevator_applied_rad=0.0, speed_mps=1.5
    )
    base.update(kw)
    return Measurement(**base)


@pytest.mark.parametrize("name", ["asmc", "smc", "pid"])
def test_without_a_speed_source_the_controller_uses_the_configured_speed(name: str) -> None:
    cfg = replace_path(ControlConfig(), "vehicle.nominal_speed_mps", 1.8)
    unknown, at_nominal, at_slow = (make_controller(cfg, name) for _ in range(3))
    differs = 0
    for k in range(100):
        m = dict(depth_m=9.9 + 0.001 * k, pitch_rad=-0.01, pitch_rate_radps=0.001)
        u = unknown.step(Measurement(**m, elevator_applied_rad=0.0), 10.0, T)
        u_nom = at_nominal.step(Measurement(**m, elevator_applied_rad=0.0, speed_mps=1.8), 10.0, T)
        u_slow = at_slow.step(Measurement(**m, elevator_applied_rad=0.0, speed_mps=1.0), 10.0, T)
        assert u == u_nom and abs(u) < cfg.law.elevator_limit_rad
        differs += u != u_slow
    assert differs > 90 and not unknown.status().safe


def test_status_before_any_step_is_nan_except_the_safe_command() -> None:
    ctl = make_controller(ControlConfig(), "asmc")
    st = ctl.status()
    assert st.elevator_cmd_rad == ControlConfig().law.safe_elevator_rad
    assert all(math.isnan(v) for v in (st.s, st.a1, st.a2, st.b, st.ref_depth_m, st.pred_error))
    ctl.step(meas(), 10.0, T)
    st = ctl.status()
    assert math.isfinite(st.s) and math.isfinite(st.b) and st.ref_depth_m == 5.0
    assert st is ctl.status()  # built once per step, on demand


@pytest.mark.parametrize("name", ["asmc", "smc", "pid"])
def test_output_never_exceeds_the_stern_plane_limit(name: str) -> None:
    cfg = ControlConfig()
    ctl = make_controller(cfg, name)
    rng = random.Random(11)
    lim = cfg.law.elevator_limit_rad
    for _ in range(3000):
        m = meas(
            depth_m=rng.uniform(-5.0, 300.0),
            pitch_rad=rng.uniform(-1.5, 1.5),
            pitch_rate_radps=rng.uniform(-3.0, 3.0),
            elevator_applied_rad=rng.uniform(-0.5, 0.5),
            speed_mps=rng.uniform(0.0, 5.0),
        )
        u = ctl.step(m, rng.uniform(0.0, 300.0), rng.choice((0.02, 0.05, 0.1)))
        assert math.isfinite(u) and abs(u) <= lim
        assert ctl.status().elevator_cmd_rad == u


BAD = (math.nan, math.inf, -math.inf)


@pytest.mark.parametrize("name", ["asmc", "smc", "pid"])
@pytest.mark.parametrize(
    "field",
    [
        "depth_m",
        "pitch_rad",
        "pitch_rate_radps",
        "elevator_applied_rad",
        "speed_mps",
        "target",
        "dt",
    ],
)
def test_non_finite_input_gives_the_safe_output(name: str, field: str) -> None:
    cfg = replace_path(ControlConfig(), "law.safe_elevator_rad", -0.05)  # small nose-up
    ctl = make_controller(cfg, name)
    for _ in range(40):  # a healthy start, off target so the output is not the safe one
        u_ok = ctl.step(meas(), 10.0, T)
    assert u_ok != -0.05
    for bad in BAD:
        target, dt = 10.0, T
        m = meas()
        if field == "target":
            target = bad
        elif field == "dt":
            dt = bad
        else:
            m = dataclasses.replace(m, **{field: bad})
        assert ctl.step(m, target, dt) == -0.05
        st = ctl.status()
        assert st.safe and st.elevator_cmd_rad == -0.05
    # and control resumes cleanly with fresh data
    u = ctl.step(meas(), 10.0, T)
    assert math.isfinite(u) and not ctl.status().safe


def test_reconfigure_keeps_the_estimator_state() -> None:
    ctl = make_controller(ControlConfig(), "asmc")
    rng = random.Random(5)
    for _ in range(200):
        ctl.step(
            meas(pitch_rate_radps=rng.gauss(0, 0.05), elevator_applied_rad=rng.gauss(0, 0.1)),
            6.0,
            T,
        )
    ident = ctl.identifier
    before = (list(ident.p), ident.updates, ctl.surface.xi)
    new = replace_path(ControlConfig(), "law.switching_gain_radps", 0.06)
    new = replace_path(new, "identifier.dead_zone_radps", 0.01)
    ctl.reconfigure(new)
    assert ctl.identifier is ident
    assert (list(ident.p), ident.updates, ctl.surface.xi) == before
    assert ident.dead_zone == 0.01 and ctl.cfg.law.switching_gain_radps == 0.06


def test_divergent_estimates_fall_back_to_the_nominal_model() -> None:
    ctl = make_controller(ControlConfig(), "asmc")
    ctl.step(meas(), 6.0, T)
    ctl.identifier.set_estimate((5.0, 3.0, -0.08))  # |alpha_q| = 80 1/s: not a vehicle
    u = ctl.step(meas(), 6.0, T)
    st = ctl.status()
    assert st.fallback and math.isfinite(u)
    smc = make_controller(ControlConfig(), "smc")
    smc.step(meas(), 6.0, T)
    assert u == pytest.approx(smc.step(meas(), 6.0, T), abs=0.05)
