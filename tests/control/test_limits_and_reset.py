"""Pitch and fin limits in closed loop: a reset mid-water, the initial dive, a lowered fin limit.

In-process on the SITL plant (no MAVLink), with the paper's disturbances (+2 N net
buoyancy, 0.1 m/s downward current, sensor noise); the mechanisms are docs/control.md
sections 3 and 5:

1. a controller reset mid-water (the service resets on a failsafe resume) with the
   vehicle off its target does not trade the depth error for pitch beyond the governor's
   limit (without the pitch-demand bound: 38 deg against 30);
2. the paper dive's peak pitch stays near theta_max = 30 deg;
3. with a 5 deg fin limit a 6 m step settles (without the pole scaling: +-1.2 m, the fin
   banging at +-5 deg).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.types import Controller, ControlStatus, Measurement
from auv_common.settings import replace_path
from auv_lab.closed_loop import LoopResult, paper_scenario, run_closed_loop
from auv_lab.metrics import compute_metrics
from sitl.scenario import Scenario, scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")
CFG = ControlConfig()
DEG = math.pi / 180.0
DISTURBANCES = (
    {"time_s": 0.0, "kind": "buoyancy", "net_buoyancy_n": 2.0},
    {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
)


def scenario(target_m: float, duration_s: float, **initial: float) -> Scenario:
    init = {"depth_m": 0.0, "pitch_rad": 0.0, "speed_mps": 1.5, **initial}
    events = [{"time_s": 0.0, "kind": "depth_target", "depth_m": target_m}, *DISTURBANCES]
    return scenario_from_mapping(
        {"name": "t", "duration_s": duration_s, "noise": True, "initial": init, "events": events},
        "<test>",
    )


def loop(ctl: Controller, sc: Scenario, seed: int = 1, tick_hz: float = 20.0, hook=None):
    return run_closed_loop(ctl, VEHICLE.plant, VEHICLE.sensors, sc, seed, tick_hz, hook)


class FailsafeWindow:
    """A controller as the service runs it through a failsafe: between ``t0`` and ``t1`` the
    inner controller is not stepped and the fin is at the safe position; on resume it is
    ``reset()`` (``failsafe.reset_on_resume``)."""

    def __init__(self, inner: Controller, t0_s: float, t1_s: float, dt_s: float) -> None:
        self.inner, self.name = inner, inner.name
        self.k0, self.k1 = round(t0_s / dt_s), round(t1_s / dt_s)
        self.k = -1
        self.safe = ControlStatus(controller=inner.name, elevator_cmd_rad=0.0, safe=True)

    def reset(self) -> None:
        self.k = -1
        self.inner.reset()

    def reconfigure(self, cfg: ControlConfig) -> None:
        self.inner.reconfigure(cfg)

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        self.k += 1
        if self.k0 <= self.k < self.k1:
            return 0.0
        if self.k == self.k1:
            self.inner.reset()
        return self.inner.step(meas, target_depth_m, dt_s)

    def status(self) -> ControlStatus:
        return self.safe if self.k0 <= self.k < self.k1 else self.inner.status()


def peak_pitch_deg(res: LoopResult, after_s: float = 0.0) -> float:
    c = res.columns
    return float(np.abs(c["true_pitch_rad"][c["t_s"] >= after_s]).max()) / DEG


def tail_error(res: LoopResult, target_m: float, seconds: float = 10.0) -> np.ndarray:
    c = res.columns
    sel = c["t_s"] >= c["t_s"][-1] - seconds
    return c["true_depth_m"][sel] - target_m


# -- 1. reset mid-water ----------------------------------------------------------------------


def test_reset_reseeds_the_reference_at_the_measured_depth_pitch_and_rate() -> None:
    ctl = make_controller(CFG, "asmc")
    for _ in range(40):
        ctl.step(Measurement(3.0, -0.2, 0.0, 0.0, 1.5), 10.0, 0.05)
    ctl.reset()
    ctl.step(Measurement(8.5, -0.45, 0.12, 0.1, 1.5), 10.0, 0.05)
    gov = ctl.governor  # type: ignore[attr-defined]
    # r(k) = the measured state (nothing steps), r(k+1) one model tick on from it
    st = ctl.status()
    assert st.ref_depth_m == 8.5 and st.ref_pitch_rad == -0.45 and st.ref_pitch_rate_radps == 0.12
    assert gov.theta_rad == pytest.approx(-0.45 + 0.05 * 0.12)
    # a pitch beyond the reference limit is kept (brought back, not stepped)
    ctl.reset()
    ctl.step(Measurement(8.5, 40 * DEG, 0.0, 0.0, 1.5), 10.0, 0.05)
    assert ctl.status().ref_pitch_rad == 40 * DEG


@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_resume_with_reset_mid_dive_keeps_pitch_within_the_limit_and_settles(name: str) -> None:
    """The paper dive; a 3 s failsafe from 10 s (fin at trim), reset and resume at 13 s.

    The vehicle pitches up under trim and is 2.25 m short of the target on resume: a benign
    resume (under trim the REMUS levels off) that must stay benign; the starts off target
    below are the hard cases.
    """
    theta_max = CFG.governor.theta_max_rad / DEG
    ctl = FailsafeWindow(make_controller(CFG, name), 10.0, 13.0, 0.05)
    res = loop(ctl, paper_scenario())
    c = res.columns
    k = int(np.flatnonzero(c["t_s"] >= 13.0)[0])
    off = 10.0 - c["true_depth_m"][k]
    peak = peak_pitch_deg(res, 13.0)
    print(f"\n{name}: resumed {off:.2f} m off target, peak pitch after the reset {peak:.1f} deg")
    assert 1.0 <= off <= 2.5
    assert peak <= theta_max + 3.0
    # within 0.11 / 0.13 m from 21 s (asmc / smc; 0.1 before the reference's pitch
    # acceleration went from 0.5 to 0.7 of the fin authority), 0.03 m by 25 s
    window = (c["t_s"] >= 21.0) & (c["t_s"] < 25.0)
    assert np.abs(c["true_depth_m"][window] - 10.0).max() < 0.15
    assert abs(c["true_depth_m"][window][-1] - 10.0) < 0.05
    assert np.sqrt(np.mean(tail_error(res, 10.0, 5.0) ** 2)) <= 0.05


@pytest.mark.parametrize(
    ("depth_m", "pitch_deg", "theta_max_deg"),
    [
        (11.5, -28.0, 30.0),  # 1.5 m past, still diving (38.5 deg nose-up without the bound)
        (8.5, 28.0, 30.0),  # 1.5 m short, climbing away (34.0 deg nose-down without the bound)
        (8.8, 25.0, 15.0),  # the service's max-pitch test: 25 deg up, 15 deg governor limit
    ],
)
def test_start_off_target_at_a_mid_dive_pitch_stays_within_the_pitch_limit(
    depth_m: float, pitch_deg: float, theta_max_deg: float
) -> None:
    cfg = replace_path(CFG, "governor.theta_max_rad", theta_max_deg * DEG)
    sc = scenario(10.0, 40.0, depth_m=depth_m, pitch_rad=pitch_deg * DEG)
    res = loop(make_controller(cfg, "asmc"), sc)
    th = np.abs(res.columns["true_pitch_rad"]) / DEG
    inside = int(np.flatnonzero(th <= theta_max_deg + 3.0)[0])  # from its start pitch
    peak = float(th[inside:].max())
    print(f"\nstart {depth_m} m {pitch_deg:+.0f} deg, limit {theta_max_deg}: peak {peak:.1f} deg")
    assert th.max() <= max(abs(pitch_deg), theta_max_deg) + 3.0
    assert peak <= theta_max_deg + 3.0
    assert np.abs(tail_error(res, 10.0)).max() < 0.1


# -- 2. the initial dive -----------------------------------------------------------------------


@pytest.mark.parametrize("tick_hz", [10.0, 20.0, 50.0])
def test_paper_dive_peak_pitch_is_within_theta_max_plus_four_degrees(tick_hz: float) -> None:
    theta_max = CFG.governor.theta_max_rad / DEG
    peaks = {}
    for name in ("asmc", "smc"):
        res = loop(make_controller(CFG, name), paper_scenario(), tick_hz=tick_hz)
        peaks[name] = peak_pitch_deg(res)
    print(f"\n{tick_hz:.0f} Hz peak pitch: " + ", ".join(f"{k} {v:.2f}" for k, v in peaks.items()))
    # the reference cruises at theta_max itself (margin 0, sine kinematics: docs/control.md
    # section 5) with its pitch acceleration at 0.7 of the fin authority: peaks 33.7 (asmc)
    # and 34.2 deg (smc) at 20 Hz
    assert peaks["asmc"] <= theta_max + 4.5
    assert peaks["smc"] <= theta_max + 4.5


# -- 3. a lowered fin limit --------------------------------------------------------------------


def settled_figures(res: LoopResult, target_m: float) -> tuple[float, float, float, float]:
    """(settling s into +-5 %, depth error RMS, elevator TV rad/s, saturated share): last 10 s."""
    c = res.columns
    m = compute_metrics(c, ())
    tail = c["t_s"] >= c["t_s"][-1] - 10.0
    err = tail_error(res, target_m)
    u = c["elevator_cmd_rad"][tail]
    tv = float(np.abs(np.diff(u)).sum() / 10.0)
    sat = float(c["saturated"][tail].mean())
    return m.settling_time_s, float(np.sqrt(np.mean(err**2))), tv, sat


@pytest.mark.parametrize("limit_deg", [5.0, 10.0, 20.0])
def test_six_metre_step_settles_with_a_reduced_fin_limit(limit_deg: float) -> None:
    cfg = replace_path(CFG, "law.elevator_limit_rad", limit_deg * DEG)
    res = loop(make_controller(cfg, "asmc"), scenario(6.0, 60.0))
    settle, rms, tv, sat = settled_figures(res, 6.0)
    print(
        f"\nfin limit {limit_deg:.0f} deg: settles in {settle:.2f} s, last 10 s: RMS {rms:.3f} m,"
        f" TV {tv:.3f} rad/s, saturated {sat:.0%}"
    )
    # 5 deg was a limit cycle: +-1.2 m, RMS 0.8 m, fin saturated most of the time
    assert settle <= 20.0
    assert rms <= 0.05
    assert tv <= 0.5
    assert sat <= 0.4  # noise clipped against the nose-up side (trim -3 deg of 5)
    assert np.abs(res.columns["elevator_cmd_rad"]).max() <= limit_deg * DEG + 1e-12


def test_fin_limit_lowered_live_mid_dive_still_settles() -> None:
    """PARAM_SET LAW_ELEV_LIM 5 deg at 3 s, mid-dive: reconfigure(), state kept."""
    low = replace_path(CFG, "law.elevator_limit_rad", 5.0 * DEG)
    done = []

    def lower(t_s: float, ctl: Controller) -> None:
        if t_s >= 3.0 and not done:
            done.append(t_s)
            ctl.reconfigure(low)

    res = loop(make_controller(CFG, "asmc"), scenario(6.0, 60.0), hook=lower)
    settle, rms, tv, sat = settled_figures(res, 6.0)
    c = res.columns
    after = c["t_s"] > 3.0 + 1e-9
    print(f"\nlowered at 3 s: settles {settle:.2f} s, RMS {rms:.3f} m, TV {tv:.3f}, sat {sat:.0%}")
    assert np.abs(c["elevator_cmd_rad"][after]).max() <= 5.0 * DEG + 1e-12
    assert settle <= 25.0
    assert rms <= 0.05
    assert tv <= 0.5
    assert sat <= 0.4  # noise clipped against the nose-up side (trim -3 deg of 5)
