"""Adaptation across the plant family: identifier health, speed scheduling, smc's observer.

In-process on the SITL plant (no MAVLink). docs/control.md section 2 gives the mechanisms,
docs/history.md the figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.controllers import SlidingModeController
from autopilot.control.factory import make_controller
from autopilot.control.types import Measurement
from auv_common.settings import replace_path
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from auv_lab.spec import Spec, fair_case
from sitl.scenario import Scenario, scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")
CFG = ControlConfig()
T = 0.05


def depth_steps(duration_s: float = 40.0) -> Scenario:
    """5 m -> 8 m at 10 s -> 5 m at 25 s: pitch excitation for the identifier."""
    events = [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 10.0, "kind": "depth_target", "depth_m": 8.0},
        {"time_s": 25.0, "kind": "depth_target", "depth_m": 5.0},
    ]
    return scenario_from_mapping(
        {
            "name": "steps",
            "duration_s": duration_s,
            "noise": True,
            "initial": {"depth_m": 5.0, "pitch_rad": 0.0, "speed_mps": 1.5},
            "events": events,
        },
        "<test>",
    )


def inject_divergence(cfg: ControlConfig, t_inject: float = 11.0):
    """asmc on the depth steps; at ``t_inject`` (mid-manoeuvre) its estimate is corrupted
    (A11 off by 0.02 = 0.4 1/s of damping, A12 x0.1, B1 x3: within the |alpha| guard)."""
    ctl = make_controller(cfg, "asmc")
    assert isinstance(ctl, SlidingModeController)
    log: list[tuple[float, bool]] = []

    def hook(t: float, c) -> None:
        if abs(t - t_inject) < 1e-6:
            p = c.identifier.p
            c.identifier.set_estimate((p[0] - 0.02, p[1] * 0.1, p[2] * 3.0))
        log.append((t, c.status().fallback))

    res = run_closed_loop(ctl, VEHICLE.plant, VEHICLE.sensors, depth_steps(), 1, 20.0, hook)
    return ctl, log, res


def transitions(log: list[tuple[float, bool]]) -> list[tuple[float, bool]]:
    return [(t, f) for (t, f), (_, f0) in zip(log[1:], log[:-1], strict=True) if f != f0]


def test_a_diverged_estimate_falls_back_within_5_s_and_reengages_with_hysteresis() -> None:
    ctl, log, res = inject_divergence(CFG)
    changes = transitions(log)
    print(f"\nfallback transitions after the corruption at 11 s: {changes}")
    assert changes and changes[0][1] is True
    t_fallback = changes[0][0] - 11.0
    assert t_fallback <= 5.0  # detected and on the nominal model within 5 s
    assert len(changes) == 2 and changes[1][1] is False  # back once, no flapping
    t_back = changes[1][0] - changes[0][0]
    assert CFG.identifier.reengage_after_s <= t_back <= 10.0
    assert ctl.supervisor.status().fallbacks == 1
    c = res.columns
    tail = c["t_s"] > 35.0
    assert np.max(np.abs(c["true_depth_m"][tail] - 5.0)) < 0.1  # and the depth is held


def test_without_the_health_monitor_the_corrupted_estimate_is_used() -> None:
    off = replace_path(CFG, "identifier.health_window_s", 0.0)
    _, log, _ = inject_divergence(off)
    assert transitions(log) == []  # the |alpha| guard alone does not see it


def test_the_health_monitor_is_quiet_on_the_paper_scenario() -> None:
    ctl = make_controller(CFG, "asmc")
    flags: list[bool] = []
    run_closed_loop(
        ctl,
        VEHICLE.plant,
        VEHICLE.sensors,
        paper_scenario(),
        1,
        20.0,
        lambda t, c: flags.append(c.status().fallback),
    )
    assert not any(flags)


def test_reengage_ratio_must_be_below_the_fallback_ratio() -> None:
    with pytest.raises(ValueError, match="hysteresis"):
        replace_path(CFG, "identifier.reengage_ratio", 5.0)


def test_the_estimate_is_carried_to_a_new_speed() -> None:
    """beta ~ u0^2 and alpha_q ~ u0: at 1.5 -> 2.0 m/s the estimate's b scales by (4/3)^2
    and its A11 - 1 by 4/3 at once (A12, the restoring moment, does not move)."""
    ctl = make_controller(CFG, "asmc")
    m = dict(depth_m=5.0, pitch_rad=0.0, pitch_rate_radps=0.0, elevator_applied_rad=0.0)
    for _ in range(3):
        ctl.step(Measurement(**m, speed_mps=1.5), 5.0, T)
    p = list(ctl.identifier.p)
    ctl.identifier.set_estimate((1.0 + 0.7 * (p[0] - 1.0), p[1] * 1.2, p[2] * 0.6))
    before = list(ctl.identifier.p)
    ctl.step(Measurement(**m, speed_mps=2.0), 5.0, T)
    after = ctl.identifier.p
    r = 2.0 / 1.5
    assert after[2] == pytest.approx(before[2] * r * r, rel=1e-3)
    assert after[0] - 1.0 == pytest.approx((before[0] - 1.0) * r, rel=1e-3)
    assert after[1] == pytest.approx(before[1], rel=1e-3)


def test_smc_keeps_its_own_observer_setting() -> None:
    """Tuning asmc's observer leaves smc alone; smc_observer is smc's."""
    tuned = replace_path(CFG, "observer.pitch_rate_bandwidth_radps", 2.0)
    tuned = replace_path(tuned, "observer.bias_bandwidth_radps", 0.6)
    runs = {}
    for label, cfg in (
        ("default", CFG),
        ("asmc observer tuned", tuned),
        ("smc observer tuned", replace_path(CFG, "smc_observer.pitch_rate_bandwidth_radps", 2.0)),
    ):
        res = run_closed_loop(
            make_controller(cfg, "smc"), VEHICLE.plant, VEHICLE.sensors, paper_scenario(), 1
        )
        runs[label] = res.columns["elevator_cmd_rad"]
    assert np.array_equal(runs["default"], runs["asmc observer tuned"])
    assert not np.array_equal(runs["default"], runs["smc observer tuned"])
    assert CFG.smc_observer.pitch_rate_bandwidth_radps != CFG.observer.pitch_rate_bandwidth_radps
    assert np.isfinite(runs["default"]).all()


def fin_x4(cfg: ControlConfig) -> tuple[list[tuple[float, bool]], list[float]]:
    """The reliability case in-process: fin effectiveness x4 at 6 s (coefficients scaled,
    added mass not) against an estimate bound of 2.2 /s^2, depth steps for excitation.
    Returns the fallback transitions and the times of the covariance restarts."""
    events = [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 6.0, "kind": "scale_coefficients", "factor": 4.0, "added_mass": False},
        {"time_s": 6.0, "kind": "depth_target", "depth_m": 7.0},
        {"time_s": 16.0, "kind": "depth_target", "depth_m": 5.0},
    ]
    sc = scenario_from_mapping(
        {
            "name": "fin4",
            "duration_s": 40.0,
            "noise": True,
            "initial": {"depth_m": 5.0, "pitch_rad": 0.0, "speed_mps": 1.5},
            "events": events,
        },
        "<test>",
    )
    ctl = make_controller(replace_path(cfg, "identifier.alpha_abs_max_per_s2", 2.2), "asmc")
    assert isinstance(ctl, SlidingModeController)
    log: list[tuple[float, bool]] = []
    restarts: list[float] = []
    seen = [0]

    def hook(t: float, c) -> None:
        log.append((t - T, c.status().fallback))  # the status of the tick before t
        if c.supervisor.status().restarts != seen[0]:
            seen[0] = c.supervisor.status().restarts
            restarts.append(t - T)

    run_closed_loop(ctl, VEHICLE.plant, VEHICLE.sensors, sc, 1, 20.0, hook)
    return transitions(log), restarts


def test_a_covariance_restart_cuts_the_fin_x4_fallback_from_27_to_10_s() -> None:
    """The 3-parameter regression's effective fin over the 5 s after the change is still
    within the 2.2 /s^2 bound (batch fit 6.5-12 s: alpha_q -2.0, beta -1.6 /s^2), so no
    estimate of it can leave the bound within 5 s (docs/history.md, the robust-adaptation
    rounds); the restart removes the old information's drag: fallback 9.05 s after the
    change instead of 26.45 s without it (in-process, seed 1), the restart itself 2.0-2.5 s
    after the change."""
    on = replace_path(CFG, "identifier.restart_correlation", 0.5)
    changes, restarts = fin_x4(on)
    print(f"\nrestart on: fallback transitions {changes}, restarts {restarts}")
    assert changes and changes[0][1] is True
    assert changes[0][0] - 6.0 <= 12.0
    assert len(changes) == 1  # the |alpha| guard's hysteresis: no flapping at the bound
    assert restarts and 6.0 < restarts[0] <= 9.0
    spec = Spec()
    scenario, plant_spec = fair_case(
        paper_scenario(), VEHICLE.plant, CFG.governor.theta_max_rad, spec
    )
    restarted: list[int] = []
    res = run_closed_loop(
        make_controller(on, "asmc"),
        VEHICLE.plant,
        VEHICLE.sensors,
        scenario,
        1,
        20.0,
        lambda t, c: restarted.append(c.supervisor.status().restarts),
    )
    # on the paper scenario it fires once, at 6.1 s (the cruise at the full pitch limit,
    # docs/control.md section 5, gives the first memory_s's estimate a correlated error), and costs
    # nothing that the spec or the chatter bound sees
    assert max(restarted) <= 1
    m = spec.metrics(res.columns, res.event_times_s)
    assert all(plant_spec.judge(m).values())
    assert m.elevator_tv_radps < 0.4
    changes_off, restarts_off = fin_x4(CFG)
    print(f"restart off: fallback transitions {changes_off}")
    assert not restarts_off  # off by default
    assert changes_off and changes_off[0][0] - 6.0 >= 20.0
    assert len(changes_off) == 1  # without the hysteresis: on / off / on at 33.2 / 33.3 / 33.35 s


def test_the_alpha_guard_reengages_only_after_the_estimate_stayed_inside_with_margin() -> None:
    """Out at the bound; back once every estimate has been within 0.9 of it for
    reengage_after_s (3 s); an excursion back to 0.95 of the bound restarts the count."""
    ctl = make_controller(CFG, "asmc")
    assert isinstance(ctl, SlidingModeController)
    lim = CFG.identifier.alpha_abs_max_per_s2 * T
    row = (1.0 - 0.36 * T, -0.70 * T)

    def out(b1: float) -> bool:
        return ctl.supervisor.beyond_bound(row[0], row[1], b1, 0.0, lim, T)

    assert not out(-1.66 * T)
    assert out(-1.01 * lim)  # beyond: nominal at once
    assert out(-0.95 * lim)  # inside, but not by the margin
    flags = [out(-0.5 * lim) for _ in range(59)]  # 2.95 s inside the margin
    assert all(flags)
    assert out(-0.95 * lim)  # back near the bound: the count restarts
    flags = [out(-0.5 * lim) for _ in range(60)]
    assert all(flags[:-1]) and not flags[-1]  # 3.0 s inside: the estimate is used again


def paper_b_errors(cfg: ControlConfig) -> tuple[float, float, bool]:
    """asmc on the paper scenario (seed 1): the identified b's relative error against the
    3-state truth at 25 s and at 50 s, and whether the fair spec is met."""
    from auv_lab.estimation import convergence
    from auv_lab.spec import Spec, plant_spec

    sc = paper_scenario()
    res = run_closed_loop(make_controller(cfg, "asmc"), VEHICLE.plant, VEHICLE.sensors, sc, 1)
    c = res.columns
    truth = np.column_stack([c["true_a1"], c["true_a2"], c["true_b"]])
    before, after = convergence(c, truth, [25.0])
    spec = Spec()
    met = plant_spec(sc, VEHICLE.plant, cfg.governor.theta_max_rad, spec).judge(
        spec.metrics(c, res.event_times_s)
    )
    return before.final_error_truth["b"], after.final_error_truth["b"], all(met.values())


def test_the_heave_regressor_brings_b_closer_to_the_3_state_truth() -> None:
    """identifier.heave_regressor (off by default): the depth observer's vertical velocity,
    low-passed at 1 rad/s, as a 4th regressor, its term added to the law's d. On the paper
    scenario b's error against the 3-state truth goes +39 -> +36 % at 25 s and +41 -> +30 %
    at 50 s, the spec is still met (docs/control.md section 2; on the campaign, 100 cases,
    seed 7: 75/100 against 76/100 off, so not the default)."""
    off = paper_b_errors(CFG)
    on_cfg = replace_path(CFG, "identifier.heave_regressor", True)
    on = paper_b_errors(on_cfg)
    print(f"\nb error vs truth at 25 / 50 s: off {off[0]:+.3f} / {off[1]:+.3f}, "
          f"heave {on[0]:+.3f} / {on[1]:+.3f}")  # fmt: skip
    assert off[2] and on[2]
    assert abs(on[0]) < abs(off[0])
    assert abs(on[1]) < abs(off[1]) - 0.08
    # switching it live changes the regression's shape: the identifier restarts (4, then 5
    # parameters with the bias), and the law keeps giving finite, limited commands
    ctl = make_controller(CFG, "asmc")
    assert isinstance(ctl, SlidingModeController)
    meas = Measurement(5.0, 0.01, 0.0, 0.0, 1.5)
    for cfg, n in ((on_cfg, 4), (replace_path(on_cfg, "identifier.estimate_bias", True), 5)):
        ctl.step(meas, 6.0, T)
        ctl.reconfigure(cfg)
        for _ in range(3):
            u = ctl.step(meas, 6.0, T)
            assert np.isfinite(u) and abs(u) <= CFG.law.elevator_limit_rad
        assert ctl.identifier is not None and ctl.identifier.n == n
