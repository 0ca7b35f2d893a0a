"""The experiment report (auv_lab.report, auv-experiment): the spec column, the scenario in
words, captions, degrees, the estimation plot only for estimating controllers, and one-line
errors for a bad scenario. Runs come from the in-process loop (same columns as a record)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_common.settings import replace_path
from auv_lab import experiment, judge, report
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from sitl.vehicle_config import load_vehicle

VEHICLE = load_vehicle("config/vehicles/remus100.yaml")
SCENARIO = paper_scenario()
THETA_MAX = ControlConfig().governor.theta_max_rad


@pytest.fixture(scope="module")
def runs() -> list[report.RunData]:
    out = []
    # pid as the former baseline (raw target, fixed gains): a run that misses the spec
    raw_pid = replace_path(
        replace_path(ControlConfig(), "pid.reference", "step"), "pid.gains", "fixed"
    )
    for name in ("asmc", "smc", "pid"):
        cfg = raw_pid if name == "pid" else ControlConfig()
        res = run_closed_loop(
            make_controller(cfg, name), VEHICLE.plant, VEHICLE.sensors, SCENARIO, 1
        )
        c = res.columns
        out.append(
            report.RunData(
                controller=name,
                record=c,
                truth_depth_m=c["true_depth_m"],
                true_params=np.column_stack([c["true_a1"], c["true_a2"], c["true_b"]]),
                event_times_s=res.event_times_s,
            )
        )
    return out


def test_the_scenario_is_described_in_words() -> None:
    assert report.describe_scenario(SCENARIO) == (
        "50 s, sensor noise on; starts at 0 m, pitch 0 deg, 1.5 m/s. "
        "At 0 s: depth target 10 m; net buoyancy +2 N; current 0.1 m/s down and 0 m/s ahead. "
        "At 25 s: every hydrodynamic coefficient x1.25; vehicle displaced +0.5 m in depth."
    )


def test_table_says_what_was_judged_with_the_fair_limit_pass_fail_and_degrees(
    runs: list[report.RunData],
) -> None:
    plan = judge.plan(SCENARIO, VEHICLE.plant, THETA_MAX)
    verdicts = {r.controller: judge.evaluate(plan, r.record) for r in runs}
    table = report.metrics_table(plan, verdicts)
    lines = table.splitlines()
    assert lines[0] == "| metric | spec | asmc | smc | pid |"
    assert lines[2].startswith(
        "| **step 1: 0 -> 10 m at 0 s** | 1.5 m/s: T = 11.8 s, settling limit 15.9 s "
        "(pitch-limited way in: 14 s), upset at 25 s (scale_coefficients, displace_depth) |"
    )
    settling = next(ln for ln in lines if ln.startswith("| settling_time_s | <= 15.9 s |"))
    assert settling.count(" pass") == 2 and settling.endswith("**FAIL** |")
    pitch = next(ln for ln in lines if ln.startswith("| peak_pitch_deg |"))
    shown = float(pitch.split("|")[3])
    assert shown == pytest.approx(np.degrees(verdicts["asmc"].metrics[0]["peak_pitch_rad"]), 1e-2)
    assert 25.0 < shown < 40.0  # degrees, not 0.5 rad
    assert lines[-1] == "| **meets the spec** | steps: all criteria | yes | yes | **no** |"


def _legend(fig: Any) -> list[str]:
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_depth_plot_draws_the_band_and_settling_limit_and_names_them_in_the_legend(
    runs: list[report.RunData],
) -> None:
    plan = judge.plan(SCENARIO, VEHICLE.plant, THETA_MAX)
    fig = report.depth_figure(runs, "paper", plan)
    ax = fig.axes[0]
    assert ax.get_title() == "paper: depth response (the paper's Fig. 2)"
    labels = _legend(fig)
    assert {"target", "asmc", "smc", "pid", "governor reference (dotted)", "events"} <= set(labels)
    assert "\u00b15% of the step" in labels and "settling limit" in labels
    assert "\u00b10.1 m recovery band" in labels and "recovery limit" in labels
    recovery = next(ln for ln in ax.get_lines() if ln.get_label() == "recovery limit")
    assert recovery.get_xdata()[0] == pytest.approx(25.0 + 8.0)  # back within 0.1 m by then
    limit = next(ln for ln in ax.get_lines() if ln.get_label() == "settling limit")
    assert limit.get_xdata()[0] == pytest.approx(plan.sections[0].deadlines[0].time_s)
    assert limit.get_xdata()[0] == pytest.approx(15.88, abs=0.01)
    band = next(c for c in ax.collections if c.get_label() == "\u00b15% of the step")
    lo, hi = band.get_paths()[0].vertices[:, 1].min(), band.get_paths()[0].vertices[:, 1].max()
    assert (lo, hi) == pytest.approx((9.5, 10.5))  # 5 % of the 10 m step around 10 m
    near = fig.axes[1]  # the step's bands are centimetres on 10 m: a zoomed panel below
    assert near.get_ylim() == pytest.approx((11.0, 9.0))  # target +- 2 x the 0.5 m band
    assert len(near.collections) >= 2  # both bands shaded there too
    other = report.depth_figure(runs, "hold")
    assert len(other.axes) == 1  # no plan, no zoom
    assert other.axes[0].get_title() == "hold: depth response"  # no paper figure number
    plt.close("all")


def test_pitch_and_elevator_plots_mark_their_limits_on_both_sides(
    runs: list[report.RunData],
) -> None:
    fig = report.pitch_figure(runs, "speed-change", THETA_MAX)
    assert fig.axes[0].get_title() == "speed-change: pitch response"
    assert "pitch limit \u00b130 deg" in _legend(fig)
    levels = sorted(
        ln.get_ydata()[0] for ln in fig.axes[0].get_lines() if ln.get_color() == "tab:red"
    )
    assert levels == pytest.approx([-30.0, 30.0])
    limit = ControlConfig().law.elevator_limit_rad
    fig = report.elevator_figure(runs, "speed-change", limit)
    assert f"elevator limit \u00b1{np.degrees(limit):.3g} deg" in _legend(fig)
    plt.close("all")


def test_estimation_panels_keep_the_5_percent_band_readable_beside_large_errors(
    runs: list[report.RunData],
) -> None:
    """Each panel's axis is linear within +-10 % and logarithmic beyond: the +-5 % band
    keeps a fixed share of the panel whatever b's error before the first event."""
    fig = report.estimation_figure(runs[:1], "paper")
    assert (
        fig.texts[0].get_text().startswith("paper: parameter estimation error (the paper's Fig. 5)")
    )
    b_panel = fig.axes[2]
    assert b_panel.get_yscale() == "symlog"
    lo, hi = b_panel.get_ylim()
    assert lo <= -100.0 and hi >= 100.0  # the errors of tens of percent are in range
    y = [b_panel.transData.transform((0.0, v))[1] for v in (0.0, 5.0, hi)]
    assert (y[1] - y[0]) / (y[2] - y[0]) > 0.2  # the band: over a fifth of the half-panel
    plt.close("all")


@pytest.mark.slow
def test_estimation_plot_only_for_estimating_controllers_and_every_plot_captioned(
    runs: list[report.RunData], tmp_path: Path
) -> None:
    assert [report.estimates(r) for r in runs] == [True, False, False]
    everything = report.write_plots(runs, tmp_path / "all")
    assert [p.stem for p, _ in everything] == [
        "depth",
        "pitch",
        "elevator",
        "estimation_error",
        "estimate_band",
        "sliding",
    ]
    baselines = report.write_plots(runs[1:], tmp_path / "baselines")
    assert "estimation_error" not in [p.stem for p, _ in baselines]
    assert not (tmp_path / "baselines" / "estimation_error.png").exists()
    page = report.write_markdown(tmp_path / "all", "t", "| table |", everything, ["a note"])
    text = page.read_text()
    for path, caption in everything:
        assert f"![{path.stem}]({path.name})\n\n*{caption}*" in text
        assert path.read_bytes()[:4] == b"\x89PNG"
    assert "disturbance events" in everything[0][1]


def test_asmc_and_smc_differ_in_colour_and_line_style() -> None:
    styles = {(report.COLORS[n], report.LINESTYLES[n]) for n in ("asmc", "smc", "pid")}
    assert len({c for c, _ in styles}) == 3 and len({ls for _, ls in styles}) == 3


def test_experiment_reports_a_missing_or_bad_scenario_in_one_line_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.yaml"
    assert experiment.main([str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith(
            f"error: {missing}: <file>: no such file, and no shipped scenario of that name "
            "(shipped scenarios: "
        )
        and err.count("\n") == 1
        and "paper" in err
    ), err
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "duration_s: 10\nevents:\n  - {time_s: 20, kind: depth_target, depth_m: 5}\n"
        "  - {time_s: 1, kind: warp}\n",
        encoding="utf-8",
    )
    assert experiment.main([str(bad), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and "Traceback" not in "".join(lines)
    assert lines[0].startswith(f"error: {bad}: events[0].time_s: 20 is above the maximum 10")
    assert lines[1].startswith(f"error: {bad}: events[1].kind: 'warp' is not one of")
    assert not (tmp_path / "o").exists()  # nothing started, nothing written


@pytest.mark.slow
def test_a_fault_run_gets_the_authority_panel_and_a_nominal_one_does_not(
    runs: list[report.RunData], tmp_path: Path
) -> None:
    """The shipped fin-stuck scenario, asmc in process: the monitor's health (as the flight
    record's authority_health) drawn beside depth, pitch and fin; not for the paper runs."""
    from autopilot.authority_action import health_code
    from sitl.scenario import load_scenario

    health: list[float] = []
    ctl = make_controller(ControlConfig(), "asmc")
    res = run_closed_loop(
        ctl, VEHICLE.plant, VEHICLE.sensors, load_scenario("config/scenarios/fin-stuck.yaml"), 1,
        20.0, lambda t, c: health.append(float(health_code(c.authority.status().health))),
    )  # fmt: skip
    c = dict(res.columns)
    c["authority_health"] = np.array(health[: len(c["t_s"])])
    assert c["authority_health"][-1] == 2.0  # lost by the end
    fault = report.RunData("asmc", c, c["true_depth_m"], np.zeros((len(c["t_s"]), 3)))
    assert report.authority_changed(fault)
    assert not any(report.authority_changed(r) for r in runs)
    plots = report.write_plots([fault], tmp_path / "fault")
    panel = next(p for p, caption in plots if p.stem == "authority")
    assert panel.read_bytes()[:4] == b"\x89PNG"
    assert "authority" not in [p.stem for p, _ in report.write_plots(runs, tmp_path / "nominal")]
