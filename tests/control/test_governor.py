"""Reference governor: a 10 m step stays inside the pitch, pitch-rate and fin limits."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest

from autopilot.control.governor import GovernorConfig, ReferenceGovernor
from autopilot.control.model import DiscreteModel
from autopilot.control.reference import ReferenceStage

T = 0.05


def run(speed: float, target: float = 10.0, seconds: float = 40.0, bias: float = 0.0, cfg=None):
    gov = ReferenceGovernor(cfg or GovernorConfig())
    gov.start(0.0, 0.0)
    out = [gov.current()]
    for _ in range(int(seconds / T)):
        out.append(gov.advance(target, speed, T, bias))
    return out


@pytest.mark.parametrize("sine", [True, False])
@pytest.mark.parametrize("speed", [1.0, 1.5, 2.0])
def test_ten_metre_step_stays_within_the_pitch_limits(speed: float, sine: bool) -> None:
    cfg = GovernorConfig(sine_kinematics=sine)
    refs = run(speed, cfg=cfg)
    # sine kinematics: theta_r itself within theta_max; small-angle: within sin(theta_max)
    lim = cfg.theta_max_rad if sine else math.sin(cfg.theta_max_rad)
    assert max(abs(r.theta_rad) for r in refs) <= lim + 1e-12
    assert max(abs(r.theta_rad) for r in refs) >= lim - 1e-3  # and it uses all of it
    assert max(abs(r.q_radps) for r in refs) <= cfg.pitch_rate_max_radps + 1e-12
    qdot = [(b.q_radps - a.q_radps) / T for a, b in itertools.pairwise(refs)]
    assert max(abs(x) for x in qdot) <= cfg.pitch_accel_max_radps2 + 1e-9
    rate = [(b.z_m - a.z_m) / T for a, b in itertools.pairwise(refs)]
    assert max(rate) <= speed * math.sin(cfg.theta_max_rad) + 1e-9


def test_drift_along_the_step_adds_to_the_pitch_limited_rate() -> None:
    """drift_in_rate_limit: a 0.1 m/s current down adds to u0 sin(theta_max), the rate the
    fair spec's bound assumes; without it the reference dives no faster than with none."""
    for on, extra in ((True, 0.1), (False, 0.0)):
        cfg = GovernorConfig(drift_in_rate_limit=on)
        refs = run(1.5, bias=0.1, cfg=cfg)
        rate = max((b.z_m - a.z_m) / T for a, b in itertools.pairwise(refs))
        assert rate == pytest.approx(1.5 * math.sin(cfg.theta_max_rad) + extra, abs=2e-3)


def test_braking_curve_lets_a_short_time_constant_arrive_without_overshoot() -> None:
    """tau_z = 1.5 s alone overshoots (the pitch-out is slower than the exponential asks);
    the braking curve sqrt(2 u0 q_b d) (d the distance left after the follower's lag)
    stops the reference at the target, and it is within 5 cm sooner than with tau_z = 3.2 s.
    (The curve alone: the heave lead, which starts a plant's pull-out earlier for the heave
    a reference has not, is off here.)"""
    fast = GovernorConfig(braking_pitch_rate_radps=0.0)
    braked = GovernorConfig(braking_heave_m_per_radian=0.0)
    slow = GovernorConfig(braking_pitch_rate_radps=0.0, depth_time_constant_s=3.2)

    def arrival(cfg: GovernorConfig) -> tuple[float, float]:
        refs = run(1.5, cfg=cfg)
        k = max(i for i, r in enumerate(refs) if abs(r.z_m - 10.0) > 0.05) + 1
        return k * T, max(r.z_m for r in refs) - 10.0

    t_fast, os_fast = arrival(fast)
    t_brake, os_brake = arrival(braked)
    t_slow, os_slow = arrival(slow)
    print(
        f"\nwithin 5 cm: tau 1.5 {t_fast:.2f} s (overshoot {os_fast:.3f} m); braked "
        f"{t_brake:.2f} s ({os_brake:.3f}); tau 3.2 {t_slow:.2f} s ({os_slow:.3f})"
    )
    assert os_fast > 0.05
    assert os_brake <= 0.01
    assert t_brake < t_slow - 0.5  # 17.25 against 18.55 s


@pytest.mark.parametrize("speed", [1.0, 1.5, 2.0])
def test_ten_metre_step_arrives_near_the_pitch_limited_bound_without_overshoot(
    speed: float,
) -> None:
    cfg = GovernorConfig()
    refs = run(speed)
    bound = 10.0 / (speed * math.sin(cfg.theta_max_rad))
    k = max(i for i, r in enumerate(refs) if abs(r.z_m - 10.0) > 0.5) + 1
    # braked tau_z = 1.5 s with sine kinematics
    assert k * T <= 1.25 * bound
    assert max(r.z_m for r in refs) - 10.0 <= 0.01
    assert refs[-1].z_m == pytest.approx(10.0, abs=1e-3)


@pytest.mark.parametrize("sine", [True, False])
def test_reference_is_a_trajectory_of_the_model_kinematics(sine: bool) -> None:
    refs = run(1.5, bias=0.1, cfg=GovernorConfig(sine_kinematics=sine))
    for a, b in itertools.pairwise(refs):
        climb = math.sin(a.theta_rad) if sine else a.theta_rad
        assert b.z_m - a.z_m == pytest.approx(T * (0.1 - 1.5 * climb), abs=1e-12)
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


def test_the_leash_pulls_the_reference_to_a_displaced_vehicle_but_never_past_the_target() -> None:
    gov = ReferenceGovernor(GovernorConfig(leash_m=0.2))
    gov.start(10.0, 0.0)
    gov.leash(10.5, 10.0)  # displaced 0.5 m below a reference at the target
    assert gov.z_m == pytest.approx(10.3)
    gov.leash(10.35, 10.0)  # within the leash: left alone
    assert gov.z_m == pytest.approx(10.3)
    gov = ReferenceGovernor(GovernorConfig(leash_m=0.2))
    gov.start(9.9, 0.0)  # on its way in, 0.1 m short of the target
    gov.leash(10.4, 10.0)  # the vehicle has overshot: pulled to the target, not past it
    assert gov.z_m == pytest.approx(10.0)
    off = ReferenceGovernor(GovernorConfig(leash_m=0.0))
    off.start(10.0, 0.0)
    off.leash(10.5, 10.0)
    assert off.z_m == 10.0


def test_a_slow_vehicle_brakes_earlier_than_a_fast_one_per_unit_of_its_own_rate() -> None:
    def brake_start(speed: float, exponent: float) -> float:
        """Distance to the target (m) where the reference starts to slow from its cruise."""
        cfg = GovernorConfig(braking_speed_exponent=exponent)
        refs = run(speed, cfg=cfg)
        cruise = speed * math.sin(cfg.theta_max_rad)
        for a, b in itertools.pairwise(refs):
            if a.z_m > 2.0 and (b.z_m - a.z_m) / T < 0.98 * cruise:
                return 10.0 - a.z_m
        raise AssertionError("never braked")

    # with the exponent the braking pitch rate at 1.0 m/s is 0.1 sqrt(1/1.5) = 0.082 rad/s:
    # the pitch-out starts further out than with the fixed 0.1 rad/s; at 1.5 m/s no change
    assert brake_start(1.0, 0.5) > brake_start(1.0, 0.0) + 0.1
    assert brake_start(1.5, 0.5) == pytest.approx(brake_start(1.5, 0.0), abs=1e-9)
    assert brake_start(2.0, 0.5) < brake_start(2.0, 0.0)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_pull_out_starts_earlier_by_the_depth_its_heave_will_add(direction: float) -> None:
    """The braking distance counts ``K_h |theta_hold - theta_r| cos(theta_r)``: the depth the
    pull-out's heave carries the vehicle toward the target (docs/control.md section 5). In
    a 10 m dive or climb at the pitch limit the pull-out starts that much further out."""

    def brake_start(heave_m_per_rad: float) -> tuple[float, float]:
        """(distance to the target where the reference leaves its cruise, theta_r there)."""
        cfg = GovernorConfig(braking_heave_m_per_radian=heave_m_per_rad)
        gov = ReferenceGovernor(cfg)
        gov.start(0.0, 0.0)
        target = 10.0 * direction
        cruise = 1.5 * math.sin(cfg.theta_max_rad)
        prev = gov.current()
        for _ in range(int(40.0 / T)):
            nxt = gov.advance(target, 1.5, T)
            if abs(prev.z_m) > 2.0 and abs(nxt.z_m - prev.z_m) / T < 0.98 * cruise:
                return abs(target - prev.z_m), prev.theta_rad
            prev = nxt
        raise AssertionError("never braked")

    off, _ = brake_start(0.0)
    on, theta_r = brake_start(0.55)
    lead = 0.55 * abs(theta_r) * math.cos(theta_r)  # the hold pitch is 0 without drift
    assert abs(theta_r) > 0.45  # braking from the cruise at the pitch limit
    assert on - off == pytest.approx(lead, abs=0.02)  # 0.24 m further out


def test_a_vehicle_ahead_in_the_cruise_takes_the_reference_along_but_not_in_braking() -> None:
    gov = ReferenceGovernor(GovernorConfig())
    gov.start(0.0, 0.0)
    assert gov.pull_ahead(0.05, 20.0) == 0.0  # not cruising before the first advance
    for _ in range(int(6.0 / T)):  # into the cruise of a 20 m dive: z_r about 3 m
        gov.advance(20.0, 1.5, T)
    z_r = gov.z_m
    assert 2.0 < z_r < 5.0 and gov.cruising
    assert gov.pull_ahead(z_r + 0.05, 20.0) == pytest.approx(0.05)
    assert gov.z_m == pytest.approx(z_r + 0.05)  # moved to the vehicle
    # a vehicle behind the reference, or beyond the target, leaves it where it is
    assert gov.pull_ahead(z_r - 0.2, 20.0) == 0.0
    assert gov.pull_ahead(20.5, 20.0) == 0.0
    assert gov.z_m == pytest.approx(z_r + 0.05)
    # on the braking curve the plan is kept
    while gov.z_m < 18.5:
        gov.advance(20.0, 1.5, T)
    assert not gov.cruising
    z_r = gov.z_m
    assert gov.pull_ahead(z_r + 0.1, 20.0) == 0.0 and gov.z_m == z_r


def _reference_stage(**governor: object) -> ReferenceStage:
    gc = dataclasses.replace(GovernorConfig(), **governor)
    return ReferenceStage(ReferenceGovernor(gc), gc, math.radians(20.0))


def test_reference_stage_starts_from_the_state_once_and_again_after_reset() -> None:
    stage = _reference_stage()
    model = DiscreteModel(1.0 - T * 0.36, -T * 0.704, -T * 1.661, T)
    now, _nxt, lim, started = stage.step(10.0, (0.01, 0.05, 2.0), model, 1.5, 0.0)
    assert started and now.z_m == 2.0 and now.theta_rad == 0.05  # bumpless
    assert lim == GovernorConfig().theta_max_rad  # no hold limit: theta_max
    assert not stage.step(10.0, (0.01, 0.05, 2.0), model, 1.5, 0.0)[3]
    stage.reset()
    assert not stage.governor.started
    assert stage.step(10.0, (0.0, 0.0, 4.0), model, 1.5, 0.0)[0].z_m == 4.0


def test_reference_pitch_limit_is_what_the_fin_can_hold_against_the_restoring_moment() -> None:
    stage = _reference_stage(hold_authority_fraction=0.5)
    assert math.isnan(stage.fixed_pitch_limit_rad)  # it depends on the model
    assert stage.cruise_pitch_limit_rad == GovernorConfig().theta_max_rad
    weak = DiscreteModel(1.0 - T * 0.36, -T * 0.704, -T * 0.1, T)  # beta 0.1 rad/s^2
    lim = stage.step(10.0, (0.0, 0.0, 0.0), weak, 1.5, 0.0)[2]
    hold = 0.5 * 0.1 * math.radians(20.0)
    assert lim == pytest.approx(math.asin(hold / 0.704))
