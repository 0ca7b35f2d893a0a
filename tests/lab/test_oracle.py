"""The oracle (auv_lab.oracle) and the fair spec's pitch-limited way in agree on a heavy slow
plant: attainable, and the oracle flies it in spec."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from auv_lab.campaign.case import draw, setup
from auv_lab.campaign.config import load_campaign
from auv_lab.oracle import fly_case
from auv_lab.spec import pitch_limited_settling_s

ROOT = Path(__file__).resolve().parents[2]
MONTE_CARLO = ROOT / "config" / "campaigns" / "monte-carlo.yaml"


def way_in_s(index: int) -> tuple[float, float]:
    """The check's time to the settling band and the plant's settling limit (s)."""
    campaign = load_campaign(MONTE_CARLO)
    case = setup(campaign, index, draw(campaign, index))
    theta = case.control.governor.theta_max_rad
    return pitch_limited_settling_s(case.scenario, case.plant, theta, campaign.spec), (
        case.plant_spec.settling_limit_s
    )


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_heavy_slow_plant_is_attainable_by_the_check_and_the_oracle_flies_it_in_spec() -> None:
    """Case 55 (1.15 m/s, -4.56 N): the first check's PD lost the pitch (saturated fin, the
    heave's Munk moment) and reached the band at 20.48 s against a 20.02 s limit; the
    model-inverting way in holds the limit and gets there at 17.1 s. The oracle, knowing
    the true plant, meets the whole spec with the pitch within a degree of the limit.
    Case 68 (1.08 m/s, -2.07 N) stays unattainable: the way in misses its limit."""
    best, limit = way_in_s(55)
    assert best < limit - 2.0, (best, limit)
    best_68, limit_68 = way_in_s(68)
    assert best_68 > limit_68 + 1.0, (best_68, limit_68)
    metrics, verdict, oracle_limit = fly_case(MONTE_CARLO, 55)
    assert oracle_limit == pytest.approx(limit)
    assert all(verdict.values()), (verdict, metrics)
    assert metrics.settling_time_s < limit
    assert math.degrees(metrics.peak_pitch_rad) < 30.0 + 1.0
