"""What each robustness change of docs/control.md section 10 buys, on the plants it was for.

Each test runs a case of the shipped Monte Carlo campaign (config/campaigns/monte-carlo.yaml,
seed 7, its fair per-plant spec) through the campaign's own case code in-process, with the
change and without it, and asserts the figure the change moves.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from auv_common.settings import replace_path
from auv_lab.campaign.case import draw, run_inprocess, setup
from auv_lab.campaign.config import load_campaign

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = load_campaign(ROOT / "config" / "campaigns" / "monte-carlo.yaml")


def fly(index: int, **changes: Any) -> tuple[Any, Any]:
    """(metrics, plant spec) of campaign case ``index`` (asmc) with control ``changes``."""
    case = setup(CAMPAIGN, index, draw(CAMPAIGN, index))
    control = case.control
    for key, value in changes.items():
        control = replace_path(control, key.replace("__", "."), value, "test")
    metrics, _ = run_inprocess(CAMPAIGN, dataclasses.replace(case, control=control), "asmc")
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
    # 8.1 s without (the law saturated for 2.5 s), 6.7 s with
    assert without.recovery_time_s > spec.recovery_max_s >= with_leash.recovery_time_s


@pytest.mark.timeout(120)
def test_no_integration_in_the_pull_out_leaves_no_undershoot_after_the_arrival() -> None:
    # case 14: 1.06 m/s, +1.3 N; integrated, the pull-out's depth lag wound the integral to
    # 3x its hold value and came back as a 0.1 m undershoot in the window before the event
    gated, spec = fly(14)
    always, _ = fly(14, surface__integral_max_ref_pitch_rate_radps=10.0)
    print(
        f"\nsteady RMS before the event: gated {gated.steady_rms_before_m:.3f} m, "
        f"always {always.steady_rms_before_m:.3f} m"
    )
    # 0.049 m always (at the 0.05 m limit), 0.020 m gated
    assert always.steady_rms_before_m > 2.0 * gated.steady_rms_before_m
    assert gated.steady_rms_before_m <= 0.5 * spec.steady_rms_max_m


@pytest.mark.timeout(120)
def test_speed_scaled_braking_stops_a_slow_heavy_plant_inside_the_overshoot_limit() -> None:
    # case 88: 1.03 m/s, +3.2 N (heavy): it sank through the target with the fixed rate
    scaled, spec = fly(88)
    fixed, _ = fly(88, governor__braking_speed_exponent=0.0)
    print(f"\novershoot: scaled {scaled.overshoot_m:.3f} m, fixed {fixed.overshoot_m:.3f} m")
    assert fixed.overshoot_m > spec.overshoot_max_m
    assert scaled.overshoot_m <= spec.overshoot_max_m
