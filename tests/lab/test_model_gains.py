"""The model-derived gains on a weak stern plane: the shipped weak-fin campaign (REMUS family
with a quarter of its fin moment, the model told so), flown in process."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from auv_lab.campaign.case import draw, run_inprocess, setup
from auv_lab.campaign.config import load_campaign

CAMPAIGN = Path(__file__).resolve().parents[2] / "config" / "campaigns" / "weak-fin.yaml"


def test_the_fixed_model_smc_settles_earlier_on_a_quarter_fin_with_the_model_gains() -> None:
    campaign = load_campaign(CAMPAIGN)
    case = setup(campaign, 1, draw(campaign, 1))
    bound = case.plant_spec.settling_bound_s
    ratios = {}
    for gains in ("declared", "model"):
        control = dataclasses.replace(case.control, gains=gains)
        metrics, lost = run_inprocess(campaign, dataclasses.replace(case, control=control), "smc")
        assert not lost
        assert case.plant_spec.judge(metrics)["overshoot"], (gains, metrics.overshoot_m)
        ratios[gains] = metrics.settling_time_s / bound
    # measured: 1.312 declared, 1.225 model (the poles x 0.25^(1/4) = 0.71)
    assert ratios["model"] < ratios["declared"] - 0.05, ratios
    assert ratios["model"] < 1.25, ratios
