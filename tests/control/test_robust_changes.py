"""What each robustness default (docs/control.md sections 5 and 6) buys, on its plants.

Each test runs a case of the shipped Monte Carlo campaign (config/campaigns/monte-carlo.yaml,
seed 7, its fair per-plant spec) through the campaign's own case code in-process, with the
change and without it, and asserts the figure the change moves.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from autopilot.control.factory import make_controller
from autopilot.control.model import model_speed, nominal_params, paper_from_continuous
from auv_common.settings import replace_path
from auv_lab.campaign.case import draw, run_inprocess, setup
from auv_lab.campaign.config import load_campaign
from auv_lab.closed_loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = load_campaign(ROOT / "config" / "campaigns" / "monte-carlo.yaml")


def changed_case(index: int, **changes: Any) -> Any:
    """Campaign case ``index`` with control ``changes`` (``section__field=value``)."""
    case = setup(CAMPAIGN, index, draw(CAMPAIGN, index))
    control = case.control
    for key, value in changes.items():
        control = replace_path(control, key.replace("__", "."), value, "test")
    return dataclasses.replace(case, control=control)


def fly(index: int, **changes: Any) -> tuple[Any, Any]:
    """(metrics, plant spec) of campaign case ``index`` (asmc) with control ``changes``."""
    case = changed_case(index, **changes)
    metrics, _ = run_inprocess(CAMPAIGN, case, "asmc")
    return metrics, case.plant_spec


@pytest.mark.timeout(120)
def test_the_leash_brings_a_displaced_slow_vehicle_back_within_the_recovery_limit() -> None:
    # case 16: 1.12 m/s, +2.6 N; the 0.5 m jump after the plant's settling limit
    with_leash, spec = fly(16)
    without, _ = fly(16, governor__leash_m=0.0)
    print(
        f"\nrecovery: leash {with_leash.recovery_time_s:.2f} s, "
        f"none {without.recovery_time_s:.2f} s"
    )
    # 8.13 s without (the law saturated for seconds), 4.18 s with
    assert without.recovery_time_s > spec.recovery_max_s >= with_leash.recovery_time_s


@pytest.mark.timeout(120)
def test_no_integration_in_the_pull_out_leaves_no_undershoot_after_the_arrival() -> None:
    # case 14: 1.06 m/s, +1.3 N; integrated, the pull-out's depth lag wound the integral to
    # 3x its hold value and came back as a 0.1 m undershoot in the window before the event
    # (measured before the cruise drift learning, which is off in both arms: it learns
    # the drift in the dive and leaves the pull-out's lag less to wind up, 0.040 m always)
    gated, spec = fly(14, observer__cruise_drift_time_s=0.0)
    always, _ = fly(
        14, observer__cruise_drift_time_s=0.0, surface__integral_max_ref_pitch_rate_radps=10.0
    )
    print(
        f"\nsteady RMS before the event: gated {gated.steady_rms_before_m:.3f} m, "
        f"always {always.steady_rms_before_m:.3f} m"
    )
    # 0.049 m always (at the 0.05 m limit), 0.020 m gated
    assert always.steady_rms_before_m > 2.0 * gated.steady_rms_before_m
    assert gated.steady_rms_before_m <= 0.5 * spec.steady_rms_max_m


@pytest.mark.timeout(120)
def test_speed_scaled_braking_cuts_a_slow_plants_overshoot() -> None:
    # case 88: 1.03 m/s, +3.2 N (buoyant), cruise drift learning off in both arms: with the
    # heave lead of the braking distance both rates stay inside the 0.2 m limit, and the
    # speed-scaled rate takes a third of the overshoot off (0.136 -> 0.092 m) and recovers
    # sooner (7.0 -> 4.5 s)
    scaled, spec = fly(88, observer__cruise_drift_time_s=0.0)
    fixed, _ = fly(88, observer__cruise_drift_time_s=0.0, governor__braking_speed_exponent=0.0)
    print(f"\novershoot: scaled {scaled.overshoot_m:.3f} m, fixed {fixed.overshoot_m:.3f} m")
    assert fixed.overshoot_m > 1.3 * scaled.overshoot_m
    assert scaled.overshoot_m <= spec.overshoot_max_m


@pytest.mark.timeout(120)
def test_cruise_drift_learning_lets_a_sinking_plant_dive_at_its_own_rate() -> None:
    # case 3: 1.22 m/s, -3.5 N (sinks) and the 0.1 m/s current down: held to the model's
    # kinematics the vehicle dived at 23.5 deg instead of the 30 deg limit, 0.63 m/s
    # against the 0.71 m/s of the bound, while the integral wound up to 0.5 m s
    learnt, spec = fly(3)
    held, _ = fly(3, observer__cruise_drift_time_s=0.0)
    print(
        f"\nsettling: learnt {learnt.settling_time_s:.2f} s, held {held.settling_time_s:.2f} s "
        f"(bound {spec.settling_bound_s:.2f} s); overshoot {learnt.overshoot_m:.3f} / "
        f"{held.overshoot_m:.3f} m"
    )
    # 17.7 s (1.26 T) held, 16.6 s (1.18 T) learnt
    assert held.settling_time_s - learnt.settling_time_s > 0.8
    assert learnt.settling_time_s < 1.2 * spec.settling_bound_s
    assert learnt.overshoot_m <= spec.overshoot_max_m


@pytest.mark.timeout(120)
def test_the_drift_learnt_in_the_cruise_is_the_status_drift() -> None:
    # case 3 again: the drift the status (and the flight record's drift_mps) reports at the
    # end of the cruise, with the learning and without it (the observer's slow pole alone)
    def drift_at_13_s(**changes: Any) -> float:
        case = changed_case(3, **changes)
        res = run_closed_loop(
            make_controller(case.control, "asmc"), case.plant, case.sensors, case.scenario,
            case.noise_seed, case.tick_hz,
        )  # fmt: skip
        t = res.columns["t_s"]
        return float(res.columns["drift_mps"][t.searchsorted(13.0)])

    learnt, held = drift_at_13_s(), drift_at_13_s(observer__cruise_drift_time_s=0.0)
    print(f"\ndrift at 13 s: learnt {learnt:.3f} m/s, slow estimate alone {held:.3f} m/s")
    # 0.105 against 0.027 m/s: the 0.1 m/s current plus the sink, less the angle of attack
    assert learnt > 0.08 and learnt > 3.0 * held


@pytest.mark.timeout(120)
def test_the_pull_outs_heave_in_the_braking_distance_keeps_a_slow_plant_from_overshooting() -> None:
    # case 416: 1.23 m/s, +1.65 N; in the pull-out the heave carries it 0.16 m past its
    # reference: it overshoots 0.245 m with slow braking (0.08 rad/s, no lead) and 0.369 m
    # at the faster 0.1 rad/s without the lead; with both 0.182 m
    with_lead, spec = fly(416)
    without, _ = fly(416, governor__braking_heave_m_per_radian=0.0)
    slow, _ = fly(
        416, governor__braking_heave_m_per_radian=0.0, governor__braking_pitch_rate_radps=0.08
    )
    print(
        f"\novershoot: lead {with_lead.overshoot_m:.3f} m, none {without.overshoot_m:.3f} m, "
        f"slow braking {slow.overshoot_m:.3f} m"
    )
    assert without.overshoot_m > slow.overshoot_m > spec.overshoot_max_m >= with_lead.overshoot_m


@pytest.mark.timeout(120)
def test_the_law_never_flies_a_fin_weaker_than_its_floor_on_a_healthy_plant() -> None:
    # case 20: 1.08 m/s, +4.5 N (buoyant, slow): the identified b falls below a third of
    # nominal (the heave), and a law dividing by it limit-cycles on the way back from the
    # displacement: recovery 9.08 s without the floor, 7.83 s with it
    floored, spec = fly(20)
    free, _ = fly(20, identifier__law_b_floor_fraction=0.0)
    print(f"\nrecovery: floor {floored.recovery_time_s:.2f} s, none {free.recovery_time_s:.2f} s")
    assert free.recovery_time_s > spec.recovery_max_s >= floored.recovery_time_s
    # the law flies the floor, the status reports the estimate below it
    case = changed_case(20)
    ctl = make_controller(case.control, "asmc")
    seen: list[tuple[float, float]] = []
    run_closed_loop(
        ctl, case.plant, case.sensors, case.scenario, case.noise_seed, case.tick_hz,
        lambda t, c: seen.append((c.status().law_scale, c.status().b)),
    )  # fmt: skip
    speed = case.plant_spec.speed_mps
    nom = nominal_params(case.control.vehicle, model_speed(case.control.vehicle, speed))
    b_nom = paper_from_continuous(nom, 1.0 / case.tick_hz)[2]  # the nominal model's b
    floor = case.control.identifier.law_b_floor_fraction
    scales = [ls for ls, _ in seen if ls == ls]
    assert min(scales) >= floor - 1e-9
    assert min(b / b_nom for _, b in seen if b == b) < 0.9 * floor
