"""Reference governor: a 10 m step stays inside the pitch, pitch-rate and fin limits."""

from __future__ import annotations

import itertools
import math

import pytest

from autopilot.control.config import GovernorConfig
from autopilot.control.governor import ReferenceGovernor

T = 0.05


def run(speed: float, target: float = 10.0, seconds: float = 40.0, bias: float = 0.0, cfg=None):
    gov = ReferenceGovernor(cfg or GovernorConfig())
    gov.start(0.0, 0.0)
    out = [gov.current()]
    for _ in range(int(seconds / T)):
        out.append(gov.advance(target, speed, T, bias))
    return out


@pytest.mark.parametrize("speed", [1.0, 1.5, 2.0])
def test_ten_metre_step_stays_within_the_pitch_limits(speed: float) -> None:
    cfg = GovernorConfig()
    refs = run(speed)
    assert max(abs(r.theta_rad) for r in refs) <= math.sin(cfg.theta_max_rad) + 1e-12
    assert max(abs(r.q_radps) for r in refs) <= cfg.pitch_rate_max_radps + 1e-12
    qdot = [(b.q_radps - a.q_radps) / T for a, b in itertools.pairwise(refs)]
    assert max(abs(x) for x in qdot) <= cfg.pitch_accel_max_radps2 + 1e-9
    rate = [(b.z_m - a.z_m) / T for a, b in itertools.pairwise(refs)]
    assert max(rate) <= speed * math.sin(cfg.theta_max_rad) + 1e-9


@pytest.mark.parametrize("speed", [1.0, 1.5, 2.0])
def test_ten_metre_step_arrives_near_the_pitch_limited_bound_without_overshoot(
    speed: float,
) -> None:
    cfg = GovernorConfig()
    refs = run(speed)
    bound = 10.0 / (speed * math.sin(cfg.theta_max_rad))
    k = max(i for i, r in enumerate(refs) if abs(r.z_m - 10.0) > 0.5) + 1
    # tau_z = 3.2 s: 1.23x at 2 m/s (the closed-loop spec allows 1.35x for settling)
    assert k * T <= 1.25 * bound
    assert max(r.z_m for r in refs) - 10.0 <= 0.01
    assert refs[-1].z_m == pytest.approx(10.0, abs=1e-3)


def test_reference_is_a_trajectory_of_the_model_kinematics() -> None:
    refs = run(1.5, bias=0.1)
    for a, b in itertools.pairwise(refs):
        assert b.z_m - a.z_m == pytest.approx(T * (0.1 - 1.5 * a.theta_rad), abs=1e-12)
        assert b.theta_rad - a.theta_rad == pytest.approx(T * a.q_radps, abs=1e-12)


def test_drift_estimate_shifts_the_holding_pitch() -> None:
    refs = run(1.5, target=0.0, seconds=30.0, bias=0.1)  # 0.1 m/s down drift, hold 0 m
    assert refs[-1].theta_rad == pytest.approx(0.1 / 1.5, abs=1e-3)  # nose up to hold depth
    assert refs[-1].z_m == pytest.approx(0.0, abs=1e-3)


def test_reset_and_start_are_bumpless() -> None:
    gov = ReferenceGovernor(GovernorConfig())
    gov.start(4.0, 0.1)
    r = gov.current()
    assert (r.z_m, r.theta_rad, r.q_radps) == (4.0, 0.1, 0.0)
    gov.reset()
    assert not gov.started
