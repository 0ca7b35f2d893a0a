"""The fair per-plant spec (auv_lab.spec): its bound, the shifted events and each criterion."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_common.settings import replace_path
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from auv_lab.metrics import Metrics
from auv_lab.spec import (
    CRITERIA,
    Spec,
    fair_case,
    heave_coupling_ratio,
    pitch_limited_settling_s,
    settling_bound_s,
)
from sitl.vehicle_config import load_vehicle

VEHICLE = load_vehicle("config/vehicles/remus100.yaml")
THETA = ControlConfig().governor.theta_max_rad


def test_bound_is_the_dive_time_at_the_plants_speed_plus_the_current_along_the_step() -> None:
    assert settling_bound_s(10.0, 1.5, math.radians(30.0), 0.1) == pytest.approx(10.0 / 0.85)
    # a current against the step slows the dive; one the vehicle cannot beat is infinite
    assert settling_bound_s(10.0, 1.5, math.radians(30.0), -0.1) == pytest.approx(10.0 / 0.65)
    assert math.isinf(settling_bound_s(10.0, 0.1, math.radians(30.0), -0.2))


def test_slow_plant_gets_later_events_and_a_longer_run_with_the_spacing_kept() -> None:
    spec = Spec()
    base = paper_scenario()
    fast, fast_spec = fair_case(base, VEHICLE.plant, THETA, spec)
    slow_sc = dataclasses.replace(base, initial=dataclasses.replace(base.initial, speed_mps=1.0))
    slow, slow_spec = fair_case(slow_sc, VEHICLE.plant, THETA, spec)
    assert slow_spec.settling_bound_s == pytest.approx(10.0 / (1.0 * 0.5 + 0.1))
    for sc, ps in ((fast, fast_spec), (slow, slow_spec)):
        assert ps.event_time_s == pytest.approx(
            spec.settle_factor * ps.settling_bound_s + spec.settled_window_s
        )
        later = [e for e in sc.events if e.time_s > 0.0]
        assert {e.kind for e in later} == {"scale_coefficients", "displace_depth"}
        assert all(e.time_s == pytest.approx(ps.event_time_s) for e in later)
        assert sc.duration_s == pytest.approx(ps.event_time_s + spec.tail_s)
        # events at the step (buoyancy, current) stay where they were
        assert [e.kind for e in sc.events if e.time_s == 0.0] == [
            "depth_target",
            "buoyancy",
            "current",
        ]
    assert slow_spec.event_time_s > fast_spec.event_time_s


def test_a_downward_current_counts_against_an_upward_step() -> None:
    base = paper_scenario()
    up = dataclasses.replace(
        base,
        initial=dataclasses.replace(base.initial, depth_m=20.0),
    )
    _, ps = fair_case(up, VEHICLE.plant, THETA)
    assert ps.step_size_m == pytest.approx(-10.0)
    assert ps.current_along_step_mps == pytest.approx(-0.1)


def test_each_criterion_fails_on_its_own_and_never_settled_fails() -> None:
    _, ps = fair_case(paper_scenario(), VEHICLE.plant, THETA)
    good = Metrics(0.0, 10.0, ps.settling_limit_s - 1, 0.1, 0.01, 0.01, 5.0, 4.0, 0, 0, 0, 0)
    assert ps.passed(good)
    bad = {
        "settling": {"settling_time_s": ps.settling_limit_s + 0.1},
        "overshoot": {"overshoot_m": 0.25},
        "steady_before": {"steady_rms_before_m": 0.06},
        "steady_final": {"steady_rms_final_m": 0.06},
        "recovery": {"recovery_time_s": math.nan},
    }
    assert set(bad) == set(CRITERIA)
    for name, change in bad.items():
        verdict = ps.judge(dataclasses.replace(good, **change))
        assert [k for k, ok in verdict.items() if not ok] == [name]


def test_paper_plant_asmc_and_the_governed_pid_meet_the_fair_spec_the_raw_step_pid_not() -> None:
    spec = Spec()
    sc, ps = fair_case(paper_scenario(), VEHICLE.plant, THETA, spec)
    raw = replace_path(replace_path(ControlConfig(), "pid.reference", "step"), "pid.gains", "fixed")
    verdict = {}
    for label, cfg, name in (
        ("asmc", ControlConfig(), "asmc"),
        ("pid", ControlConfig(), "pid"),
        ("raw pid", raw, "pid"),
    ):
        res = run_closed_loop(
            make_controller(cfg, name), VEHICLE.plant, VEHICLE.sensors, sc, seed=1
        )
        verdict[label] = ps.judge(spec.metrics(res.columns, res.event_times_s))
    assert all(verdict["asmc"].values()), verdict
    assert all(verdict["pid"].values()), verdict
    assert not all(verdict["raw pid"].values())


def test_spec_rejects_windows_that_do_not_fit() -> None:
    with pytest.raises(ValueError, match="settled_window_s"):
        Spec(settled_window_s=1.0, steady_window_s=3.0)
    with pytest.raises(ValueError, match="tail_s"):
        Spec(tail_s=5.0)


def test_a_slow_heavy_plant_cannot_settle_in_time_even_at_the_pitch_limit() -> None:
    """The bound leaves net buoyancy out: held at the pitch limit from the step, the nominal
    plant at 1.5 m/s reaches the band at 1.19 T (limit 1.35 T); at 1.0 m/s and 4.7 N heavy
    (net buoyancy -4.7 N) it takes 1.54 T, so no pitch-limited controller can meet its
    limit."""
    nominal, spec = fair_case(paper_scenario(), VEHICLE.plant, THETA)
    best = pitch_limited_settling_s(nominal, VEHICLE.plant, THETA)
    assert best <= spec.settling_limit_s
    assert 1.05 * spec.settling_bound_s < best < 1.25 * spec.settling_bound_s
    base = paper_scenario()
    initial = dataclasses.replace(base.initial, speed_mps=1.0)
    events = tuple(
        dataclasses.replace(e, params={**e.params, "net_buoyancy_n": -4.7})
        if e.kind == "buoyancy"
        else e
        for e in base.events
    )
    buoyant, slow_spec = fair_case(
        dataclasses.replace(base, initial=initial, events=events), VEHICLE.plant, THETA
    )
    slow_best = pitch_limited_settling_s(buoyant, VEHICLE.plant, THETA)
    print(
        f"\nbest pitch-limited settling: nominal {best / spec.settling_bound_s:.2f} T, "
        f"1.0 m/s and -4.7 N {slow_best / slow_spec.settling_bound_s:.2f} T (limit 1.35 T)"
    )
    assert slow_best > slow_spec.settling_limit_s


def test_heave_coupling_ratio_is_the_munk_moment_of_0_1_mps_of_heave_over_the_whole_fin() -> None:
    """|M_uw| w / (|M_uu_delta| u delta_max) at w = 0.1 m/s: 0.745 for the nominal REMUS at
    1.5 m/s, over 1 below about 1.12 m/s; a weaker fin or a stronger Munk moment raises it."""
    p = VEHICLE.plant
    nominal = heave_coupling_ratio(p, 1.5)
    by_hand = abs(p.m_uw_kg) * 0.1 / (abs(p.m_uu_delta_kg_per_radian) * 1.5 * p.fin_limit_rad)
    assert nominal == pytest.approx(by_hand, rel=1e-12)
    assert nominal == pytest.approx(0.745, abs=0.001)
    slow = heave_coupling_ratio(p, 1.0)
    assert slow == pytest.approx(1.5 * nominal, rel=1e-12)
    assert slow > 1.0
    half_fin = dataclasses.replace(p, fin_limit_rad=p.fin_limit_rad / 2)
    assert heave_coupling_ratio(half_fin, 1.5) == pytest.approx(2 * nominal, rel=1e-12)
    munk = dataclasses.replace(p, m_uw_kg=1.4 * p.m_uw_kg)
    assert heave_coupling_ratio(munk, 1.5) == pytest.approx(1.4 * nominal, rel=1e-12)
    assert heave_coupling_ratio(p, 1.5, heave_mps=0.2) == pytest.approx(2 * nominal, rel=1e-12)
