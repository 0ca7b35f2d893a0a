"""The campaign report's plots read at a glance: undefined runs shown (at a ceiling, counted
and annotated), whole-number count ticks, share labels clear of the interval bars. Drawn
from a synthetic results table and summary (the columns a campaign writes)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from auv_lab.campaign import report
from auv_lab.campaign.config import load_campaign

CAMPAIGN = load_campaign("config/campaigns/monte-carlo.yaml")


def _rows() -> list[dict[str, str]]:
    """20 cases per controller; pid never recovers in 5 of them (empty recovery_time_s)."""
    rows = []
    rng = np.random.default_rng(3)
    for name in ("asmc", "smc", "pid"):
        for i in range(20):
            never = name == "pid" and i < 5
            rows.append({
                "controller": name,
                "settling_ratio": f"{rng.uniform(1.1, 1.3):.3f}",
                "overshoot_m": f"{rng.uniform(0.0, 0.1):.3f}",
                "steady_rms_final_m": f"{rng.uniform(0.01, 0.03):.3f}",
                "recovery_time_s": "" if never else f"{rng.uniform(2.0, 4.0):.3f}",
                "passed": "false" if never else "true",
            })  # fmt: skip
    return rows


def _summary(failed_pid: int) -> dict:
    crit = ("settling", "overshoot", "steady_before", "steady_final", "recovery")
    per = {}
    for name, passed in (("asmc", 19), ("smc", 18), ("pid", 20 - failed_pid)):
        lo, hi = (passed / 20 - 0.15, min(1.0, passed / 20 + 0.05))
        per[name] = {
            "cases": 20, "passed": passed, "share": passed / 20, "wilson95": [lo, hi],
            "failed": {c: (failed_pid if name == "pid" else 1) for c in crit},
        }  # fmt: skip
    return {"controllers": per}


def test_undefined_runs_are_drawn_at_a_ceiling_and_counted_not_dropped() -> None:
    fig = report.distributions_figure(_rows(), ["asmc", "smc", "pid"], CAMPAIGN)
    recovery = fig.axes[3]
    assert recovery.get_title() == "recovery after the event (s)"
    notes = [t.get_text() for t in recovery.texts]
    assert notes == ["5 of 20\nundefined"]
    ceiling = next(ln for ln in recovery.get_lines() if ln.get_label() == "undefined (drawn here)")
    top = ceiling.get_ydata()[0]
    assert top > CAMPAIGN.spec.recovery_max_s  # above every defined value and the limit
    # the pid box counts the five at the ceiling: its upper quartile is there, not at ~4 s
    pid_box = [
        ln for ln in recovery.get_lines()
        if len(ln.get_xdata()) and np.all(np.abs(np.asarray(ln.get_xdata()) - 3.0) < 0.5)
    ]  # fmt: skip
    assert pid_box
    assert max(float(np.max(ln.get_ydata())) for ln in pid_box) == pytest.approx(top)
    assert [t.get_text() for t in fig.axes[1].texts] == []  # nothing undefined, no note
    plt.close("all")


def test_failed_criteria_counts_have_whole_number_ticks() -> None:
    fig = report.failed_criteria_figure(_summary(failed_pid=17))
    fig.canvas.draw()
    ticks = fig.axes[0].get_yticks()
    assert len(ticks) >= 3 and all(float(t).is_integer() for t in ticks), ticks
    plt.close("all")


def test_share_labels_sit_under_the_bars_clear_of_the_intervals() -> None:
    fig = report.share_figure(_summary(failed_pid=3))
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == [
        "asmc\n95 % of 20", "smc\n90 % of 20", "pid\n85 % of 20",
    ]  # fmt: skip
    assert len(ax.texts) == 0  # no label drawn among the bars and their interval caps
    plt.close("all")
