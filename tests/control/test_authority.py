"""Stern-plane authority monitor: pure behaviour on synthetic data, then the closed loop.

Closed-loop figures (in-process SITL, asmc, 20 Hz; docs/authority.md): a fin
that jams or comes loose at the instant a depth change starts is declared ``lost`` in
about 1 s at 1.5 and 2 m/s; none of 100 varied plants on the paper scenario raises it.
"""

from __future__ import annotations

import dataclasses
import math
import random
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.authority import AuthorityConfig, AuthorityMonitor, AuthoritySample
from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_lab.closed_loop import draw_variation, paper_scenario, run_closed_loop, varied_case
from sitl.scenario import scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")
CFG = ControlConfig()
T = 0.05
ROW = (1.0 - T * 0.36, -T * 0.704, -T * 1.661)  # nominal REMUS at 1.5 m/s


def _synthetic(gain: float, n: int = 200, s: float = 1.0, seed: int = 1, fin=None, **ident) -> list:
    """A 3-state pitch plant driven by a square-wave fin; ``gain`` x the fin's effect."""
    rng = random.Random(seed)
    mon = AuthorityMonitor(AuthorityConfig())
    q = th = 0.0
    out = []
    for k in range(n):
        u = fin(k) if fin else (0.15 if (k // 10) % 2 else -0.15)
        meas_q = q + rng.gauss(0.0, 0.0052)
        out.append(mon.step(AuthoritySample(meas_q, th, u, ROW, ROW[2], s=s, **ident), T))
        q, th = ROW[0] * q + ROW[1] * th + gain * ROW[2] * u, th + T * q
    return out


def test_a_fin_that_moves_the_vehicle_is_ok_with_effectiveness_near_one() -> None:
    st = _synthetic(1.0)[-1]
    assert st.health == "ok"
    assert st.response_effectiveness == pytest.approx(1.0, abs=0.1)
    assert st.response_std < 0.1


def test_a_fin_with_no_effect_is_lost_once_the_window_is_informative() -> None:
    sts = _synthetic(0.0)
    lost = [s for s in sts if s.health == "lost"]
    assert lost, "a dead fin with a square-wave command must be found"
    first = lost[0]
    assert first.time_s < 2.0
    assert "no pitch response to the fin" in first.reason
    assert abs(first.response_effectiveness) < 0.2


def test_without_fin_motion_nothing_is_decided() -> None:
    sts = _synthetic(0.0, fin=lambda k: 0.1)
    assert all(s.health == "ok" for s in sts)
    assert not all(math.isfinite(s.response_std) and s.response_std < 0.15 for s in sts)


def test_a_dead_fin_is_not_lost_while_the_law_is_on_its_surface() -> None:
    assert all(s.health == "ok" for s in _synthetic(0.0, s=0.1))


def test_lost_latches_until_reset() -> None:
    mon = AuthorityMonitor(AuthorityConfig())
    for k in range(100):
        u = 0.15 if (k // 10) % 2 else -0.15
        mon.step(AuthoritySample(0.0, 0.0, u, ROW, ROW[2], s=1.0), T)
    assert mon.status().health == "lost"
    for _ in range(50):  # an idle fin afterwards changes nothing
        mon.step(AuthoritySample(0.0, 0.0, 0.0, ROW, ROW[2], s=0.0), T)
    assert mon.status().health == "lost"
    mon.reset()
    assert mon.status().health == "ok" and mon.status().time_s == 0.0


def test_non_finite_samples_are_skipped_and_keep_the_verdict() -> None:
    mon = AuthorityMonitor(AuthorityConfig())
    st = mon.step(AuthoritySample(0.01, 0.0, 0.1, ROW, ROW[2], s=0.5), T)
    again = mon.step(AuthoritySample(math.nan, 0.0, 0.1, ROW, ROW[2], s=0.5), T)
    assert again is st
    assert mon.step(AuthoritySample(0.0, 0.0, 0.1, ROW, 0.0), T) is st  # no nominal fin


def _informative_monitor() -> AuthorityMonitor:
    mon = AuthorityMonitor(AuthorityConfig())
    for k in range(100):
        u = 0.15 if (k // 10) % 2 else -0.15
        mon.step(AuthoritySample(0.001 * (k % 7), 0.0, u, ROW, ROW[2], s=0.1), T)
    return mon


def test_no_response_sample_spans_a_gap() -> None:
    mon = _informative_monitor()
    before = mon.status().response_effectiveness
    mon.gap()
    mon.step(AuthoritySample(0.5, 0.0, 0.15, ROW, ROW[2], s=0.1), T)  # a jump after the gap
    assert mon.status().response_effectiveness == before  # the n-step history restarted
    ungapped = _informative_monitor()
    ungapped.step(AuthoritySample(0.5, 0.0, 0.15, ROW, ROW[2], s=0.1), T)
    assert ungapped.status().response_effectiveness != before  # the same jump, no gap


def test_a_safe_tick_is_a_gap_for_the_monitor_and_leaves_no_law_record() -> None:
    from autopilot.control.types import Measurement

    ctl = make_controller(CFG, "asmc")
    m = Measurement(depth_m=5.0, pitch_rad=0.0, pitch_rate_radps=0.0, elevator_applied_rad=0.0)
    for k in range(60):  # a square-wave fin echo and a pitch rate that follows it
        u = 0.15 if (k // 10) % 2 else -0.15
        ctl.step(dataclasses.replace(m, elevator_applied_rad=u, pitch_rate_radps=-0.2 * u), 6.0, T)
    m = dataclasses.replace(m, elevator_applied_rad=0.15)
    before = ctl.authority.status().response_effectiveness
    assert math.isfinite(before)
    ctl.step(dataclasses.replace(m, pitch_rate_radps=math.nan), 6.0, T)  # safe tick
    assert ctl.status().safe
    assert ctl._record is None  # the next tick's evidence has no law s or saturation
    ctl.step(dataclasses.replace(m, pitch_rate_radps=0.3), 6.0, T)  # a jump across the gap
    assert ctl.authority.status().response_effectiveness == before  # no sample spans it


def test_a_weak_fin_confirmed_is_degraded_with_the_law_scale() -> None:
    cfg = AuthorityConfig(degraded_effectiveness=0.6, degraded_exit_effectiveness=0.6)
    weak = (ROW[0], ROW[1], 0.4 * ROW[2])
    mon = AuthorityMonitor(cfg)
    sample = AuthoritySample(0.0, 0.0, 0.0, weak, ROW[2], b_variance=0.01, b_prior_variance=0.1)
    st = mon.step(sample, T)
    assert st.health == "degraded" and st.law_scale == pytest.approx(0.4)
    assert "0.40 of nominal" in st.reason
    floor = dataclasses.replace(sample, row=(ROW[0], ROW[1], 0.05 * ROW[2]))
    assert mon.step(floor, T).law_scale == cfg.scale_min
    unsure = dataclasses.replace(sample, b_variance=0.1)
    assert AuthorityMonitor(cfg).step(unsure, T).health == "ok"  # not sure yet


def test_a_low_identified_effectiveness_that_lasts_is_confirmed() -> None:
    cfg = AuthorityConfig()  # degraded below 0.2 for degraded_hold_s = 3 s
    mon = AuthorityMonitor(cfg)
    sample = AuthoritySample(0.0, 0.0, 0.0, (ROW[0], ROW[1], 0.15 * ROW[2]), ROW[2])
    healths = [mon.step(sample, T).health for _ in range(int(4.0 / T))]
    first = healths.index("degraded")
    assert first * T == pytest.approx(cfg.degraded_hold_s, abs=2 * T)
    assert mon.status().law_scale == pytest.approx(cfg.scale_min)  # 0.15 clamped to 0.2


def test_degraded_ends_only_after_the_estimate_has_held_above_the_exit_level() -> None:
    """Hysteresis: a weak fin identified around the threshold does not flicker (and its
    law does not switch scales); degraded ends after degraded_hold_s above the exit level."""
    cfg = AuthorityConfig()  # enter < 0.2 for 3 s, leave > 0.35 for 3 s
    mon = AuthorityMonitor(cfg)
    weak = AuthoritySample(0.0, 0.0, 0.0, (ROW[0], ROW[1], 0.15 * ROW[2]), ROW[2])
    for _ in range(int(3.5 / T)):
        mon.step(weak, T)
    assert mon.status().health == "degraded"
    # the estimate wanders between 0.15 and 0.3 (below the exit level): stays degraded
    wander = [0.15 if (k // 7) % 2 else 0.3 for k in range(int(10.0 / T))]
    healths = set()
    for r in wander:
        healths.add(mon.step(dataclasses.replace(weak, row=(ROW[0], ROW[1], r * ROW[2])), T).health)
    assert healths == {"degraded"}
    assert mon.status().law_scale == pytest.approx(0.3)  # the scale follows the estimate
    healthy = dataclasses.replace(weak, row=ROW)
    after = [mon.step(healthy, T).health for _ in range(int(4.0 / T))]
    assert after.index("ok") * T == pytest.approx(cfg.degraded_hold_s, abs=2 * T)
    assert mon.status().law_scale == 1.0


def test_the_exit_level_below_the_entry_level_is_refused() -> None:
    with pytest.raises(ValueError, match="degraded_exit_effectiveness"):
        AuthorityConfig(degraded_effectiveness=0.3, degraded_exit_effectiveness=0.2)


def _degraded_controller(name: str, cfg=CFG):
    """A controller whose monitor has confirmed a fin at 0.15 of nominal (scale 0.2)."""
    ctl = make_controller(cfg, name)
    weak = AuthoritySample(0.0, 0.0, 0.0, (ROW[0], ROW[1], 0.15 * ROW[2]), ROW[2])
    for _ in range(int(3.5 / T)):
        ctl.authority.step(weak, T)
    assert ctl.authority.status().health == "degraded"
    return ctl


def test_adaptive_law_flies_the_b_floor_until_the_monitor_confirms_a_weak_fin() -> None:
    from autopilot.control.model import DiscreteModel

    nom = DiscreteModel(ROW[0], ROW[1], ROW[2], T)
    weak = DiscreteModel(ROW[0], ROW[1], 0.1 * ROW[2], T)  # a third of the floor
    frac = CFG.identifier.law_b_floor_fraction
    asmc = make_controller(CFG, "asmc")
    assert asmc.fin_authority.floored(weak, nom, fallback=False).b1 == frac * ROW[2]  # ok
    assert asmc.fin_authority.floored(nom, nom, fallback=False) is nom  # above the floor
    assert asmc.fin_authority.floored(weak, nom, fallback=True) is weak  # nominal law
    assert make_controller(CFG, "smc").fin_authority.floored(weak, nom, False) is weak
    degraded = _degraded_controller("asmc")
    assert degraded.fin_authority.floored(weak, nom, fallback=False) is weak  # believed


def test_degraded_scales_a_nominal_model_law_and_not_the_identified_one() -> None:
    from autopilot.control.model import DiscreteModel

    model = DiscreteModel(ROW[0], ROW[1], ROW[2], T)
    smc = _degraded_controller("smc")
    assert smc.fin_authority.scaled(model, fallback=False).b1 == pytest.approx(
        0.2 * ROW[2]
    )  # scale_min
    asmc = _degraded_controller("asmc")
    assert (
        asmc.fin_authority.scaled(model, fallback=False) is model
    )  # its identified B1 is the weak fin's
    assert asmc.fin_authority.scaled(model, fallback=True).b1 == pytest.approx(
        0.2 * ROW[2]
    )  # on nominal
    off = dataclasses.replace(CFG, authority=dataclasses.replace(CFG.authority, rescale_law=False))
    assert _degraded_controller("smc", off).fin_authority.scaled(model, fallback=False) is model
    assert (
        make_controller(CFG, "smc").fin_authority.scaled(model, fallback=False) is model
    )  # ok: unscaled


def test_disabled_monitor_always_reports_ok() -> None:
    mon = AuthorityMonitor(AuthorityConfig(enabled=False))
    for k in range(100):
        st = mon.step(AuthoritySample(0.0, 0.0, 0.15 * (-1) ** (k // 10), ROW, ROW[2], s=1.0), T)
    assert st.health == "ok"


def test_disabling_live_clears_a_latched_verdict() -> None:
    mon = AuthorityMonitor(AuthorityConfig())
    for k in range(100):
        mon.step(AuthoritySample(0.0, 0.0, 0.15 * (-1) ** (k // 10), ROW, ROW[2], s=1.0), T)
    assert mon.status().health == "lost"
    mon.reconfigure(AuthorityConfig(enabled=False))
    assert mon.status().health == "ok"
    mon.reconfigure(AuthorityConfig())
    assert mon.step(AuthoritySample(0.0, 0.0, 0.0, ROW, ROW[2]), T).health == "ok"


# -- closed loop -----------------------------------------------------------------------------


def _run(scenario, plant=VEHICLE.plant, seed: int = 1, name: str = "asmc", cfg=CFG):
    """The closed loop, and the monitor's verdict before every tick (after the last one)."""
    ctl = make_controller(cfg, name)
    states: list = []
    res = run_closed_loop(
        ctl, plant, VEHICLE.sensors, scenario, seed, 20.0,
        lambda t, c: states.append((t, c.authority.status())),
    )  # fmt: skip
    return res.columns, states


def _fault_case(speed: float, kind: str, target_m: float) -> object:
    """Hold 5 m; at 15 s the fault and a new depth target, together."""
    events = [
        {"time_s": 0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 15, "kind": kind},
        {"time_s": 15, "kind": "depth_target", "depth_m": target_m},
    ]
    data = {"duration_s": 25, "initial": {"depth_m": 5.0, "speed_mps": speed}, "events": events}
    return scenario_from_mapping(data, "fault")


def _first_lost(states) -> float | None:
    return next((t for t, s in states if s.health == "lost"), None)


SEEDS = range(1, 11)  # sensor-noise seeds


def _detections(kind: str, speed: float) -> dict[tuple[float, int], float | None]:
    """Time from the fault and depth change to ``lost``, per (target, seed): a dive to 10 m
    and a climb to 2 m from a 5 m hold, on each noise seed (None: not found in 10 s)."""
    out: dict[tuple[float, int], float | None] = {}
    for target in (10.0, 2.0):
        for seed in SEEDS:
            _, states = _run(_fault_case(speed, kind, target), seed=seed)
            t = _first_lost(states)
            out[target, seed] = None if t is None else round(t - 15.0, 2)
    return out


def _figures(times: dict[tuple[float, int], float | None]) -> str:
    found = [v for v in times.values() if v is not None]
    if not found:
        return f"found 0/{len(times)}"
    n = f"{len(found)}/{len(times)}"
    return f"found {n}, max {max(found):.2f} s, median {np.median(found):.2f} s"


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("kind", ["fin_stuck", "fin_disconnected"])
def test_a_dead_fin_is_found_within_3_s_of_a_depth_change_on_every_noise_seed(kind: str) -> None:
    """At 1.5 and 2.0 m/s, a dive and a climb, 10 noise seeds each: ``lost`` within 3 s of
    the fault and the depth change, never before (docs/authority.md)."""
    for speed in (1.5, 2.0):
        times = _detections(kind, speed)
        print(f"\n{kind} at {speed} m/s: {_figures(times)}")
        assert all(v is not None and 0.0 <= v <= 3.0 for v in times.values()), times


@pytest.mark.timeout(240)
@pytest.mark.parametrize("kind", ["fin_stuck", "fin_disconnected"])
def test_at_1_25_m_s_most_dead_fins_are_found_and_none_early(kind: str) -> None:
    """At 1.25 m/s the fin's authority (beta ~ u0^2) is 0.69x that at 1.5 m/s, so the
    window needs more fin motion to be informative: most cases are found (the figures
    are in docs/authority.md), some take longer than 3 s, and a few not within
    the 10 s the run allows; never before the fault."""
    times = _detections(kind, 1.25)
    print(f"\n{kind} at 1.25 m/s: {_figures(times)}")
    found = [v for v in times.values() if v is not None]
    assert all(v >= 0.0 for v in found)
    assert len(found) >= 16  # of 20
    assert np.median(found) <= 3.0


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_at_1_m_s_a_dead_fin_is_not_decided_and_never_early() -> None:
    """At 1.0 m/s (0.44x the fin authority of 1.5 m/s) the response estimate's std stays
    above max_std for most dead fins, and the horizons that would gather enough fin motion
    make healthy slow planes read as weak as a dead one (docs/authority.md): the
    response test does not decide, the stop rule finds about half. The figure is printed;
    it is never a false early alarm."""
    for kind in ("fin_stuck", "fin_disconnected"):
        times = _detections(kind, 1.0)
        print(f"\n{kind} at 1.0 m/s: {_figures(times)}")
        assert all(v is None or v >= 0.0 for v in times.values())


def _speed_change() -> object:
    events = [
        {"time_s": 0, "kind": "depth_target", "depth_m": 8.0},
        {"time_s": 15, "kind": "set_speed", "speed_mps": 1.0},
        {"time_s": 25, "kind": "depth_target", "depth_m": 4.0},
        {"time_s": 40, "kind": "set_speed", "speed_mps": 2.0},
        {"time_s": 45, "kind": "depth_target", "depth_m": 9.0},
    ]
    data = {"duration_s": 60, "initial": {"depth_m": 5.0, "speed_mps": 1.5}, "events": events}
    return scenario_from_mapping(data, "speed_change")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_no_alarm_on_the_nominal_paper_and_speed_change_scenarios(name: str) -> None:
    hold = scenario_from_mapping(
        {
            "duration_s": 30,
            "initial": {"depth_m": 5.0},
            "events": [{"time_s": 0, "kind": "depth_target", "depth_m": 5.0}],
        },
        "hold",
    )
    for sc in (hold, paper_scenario(), _speed_change()):
        for seed in (1, 2):
            _, states = _run(sc, seed=seed, name=name)
            assert all(s.health == "ok" for _, s in states), (sc.name, seed)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_no_alarm_across_100_varied_plants() -> None:
    rng = random.Random(7)
    alarms = []
    degraded = 0
    for i in range(100):
        var = draw_variation(rng)  # coefficients +-40 %, net buoyancy +-5 N, 1-2 m/s
        plant, sc = varied_case(VEHICLE.plant, var)
        _, states = _run(sc, plant=plant, seed=100 + i)
        t = _first_lost(states)
        if t is not None:
            alarms.append((i, round(var.speed_mps, 2), t))
        degraded += any(s.health == "degraded" for _, s in states)
    print(f"\nover 100 plants: {len(alarms)} lost {alarms}, {degraded} ever degraded")
    assert not alarms
    assert degraded == 0  # healthy planes are not reported weak either


GAIN_STEP_S = 30.0  # fin_gain 0.3 at 5 s; the 5 -> 10 m step at 30 s


def _weak_fin_flight(name: str, cfg=CFG, seed: int = 1) -> dict:
    """``fin_gain 0.3`` from 5 s, hold 5 m, a 5 -> 10 m step at 30 s, 1.5 m/s; the figures
    the relaxed spec judges, and what the monitor and the law said every tick."""
    events = [
        {"time_s": 0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 5, "kind": "fin_gain", "factor": 0.3},
        {"time_s": GAIN_STEP_S, "kind": "depth_target", "depth_m": 10.0},
    ]
    sc = scenario_from_mapping(
        {"duration_s": 70, "initial": {"depth_m": 5.0, "speed_mps": 1.5}, "events": events}, "g"
    )
    ctl = make_controller(cfg, name)
    ticks: list = []  # (t, monitor verdict, law scale) after the previous tick
    res = run_closed_loop(
        ctl, VEHICLE.plant, VEHICLE.sensors, sc, seed, 20.0,
        lambda t, c: ticks.append((t, c.authority.status(), c.status().law_scale)),
    )  # fmt: skip
    t, z = res.columns["t_s"], res.columns["true_depth_m"]
    err = z - 10.0
    after = t >= GAIN_STEP_S
    late = np.nonzero(np.abs(err) > 0.2)[0]
    healths = [h.health for _, h, _ in ticks]
    return {
        "overshoot_m": max(0.0, float(z[after].max()) - 10.0),
        "settled_s": float(t[late[-1]]) - GAIN_STEP_S if len(late) else 0.0,
        "rms_m": float(np.sqrt(np.mean(err[t >= GAIN_STEP_S + 30.0] ** 2))),
        "healths": healths,
        "lost_at_s": next((tk for tk, h, _ in ticks if h.health == "lost"), None),
        "degraded_at_s": next((tk for tk, h, _ in ticks if h.health == "degraded"), None),
        "scale": float(np.median([sc for tk, _, sc in ticks if tk >= GAIN_STEP_S])),
        "end": ticks[-1][1],
    }


def _print_weak(label: str, f: dict) -> None:
    print(
        f"\n{label}: overshoot {f['overshoot_m']:.3f} m, within +-0.2 m {f['settled_s']:.2f} s "
        f"after the step, RMS (last 10 s) {f['rms_m']:.4f} m, degraded from "
        f"{f['degraded_at_s']} s, lost {f['lost_at_s']}, law scale (median after the step) "
        f"{f['scale']:.3f}, end {f['end'].health} ({f['end'].reason})"
    )


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_a_plane_at_30_percent_stays_in_control_with_the_law_rescaled(name: str) -> None:
    """Relaxed spec for ``fin_gain 0.3`` (from 5 s; the 5 -> 10 m step at 30 s, 1.5 m/s):
    never ``lost``; ``degraded`` before the step and at the end; the law plans with a weak
    fin (its B1 at 0.1-0.35 of nominal: the identified b, biased low by the unmodelled
    heave, is 0.13-0.2 for a 0.3 fin; smc's law_scale floors at 0.2); overshoot <= 0.2 m;
    within +-0.2 m of 10 m by 20 s after the step; RMS over the last 10 s <= 0.05 m.

    The step comes 25 s after the fault because the identifier needs 15-17 s of the hold to
    confirm the weak fin (degraded at 20-22 s): until then smc flies its nominal law on a
    0.3 fin (docs/authority.md)."""
    f = _weak_fin_flight(name)
    _print_weak(f"fin_gain 0.3, {name}", f)
    assert f["lost_at_s"] is None
    assert f["degraded_at_s"] is not None and f["degraded_at_s"] < GAIN_STEP_S
    assert f["end"].health == "degraded"
    assert 0.1 <= f["scale"] <= 0.35
    assert f["overshoot_m"] <= 0.2
    assert f["settled_s"] <= 20.0
    assert f["rms_m"] <= 0.05


@pytest.mark.timeout(120)
def test_without_the_rescale_smc_loses_the_weak_plane() -> None:
    """The same case, smc with ``rescale_law: false`` (the verdict only reported): its
    nominal law drives a 0.3 fin into a limit cycle at the hold, the monitor then reads the
    weak fin as dead (``lost``), and the depth is not held: the rescale is what keeps it."""
    off = dataclasses.replace(CFG, authority=dataclasses.replace(CFG.authority, rescale_law=False))
    f = _weak_fin_flight("smc", cfg=off)
    _print_weak("fin_gain 0.3, smc without the rescale", f)
    assert f["scale"] == pytest.approx(1.0)  # the law planned with the nominal fin
    assert f["lost_at_s"] is not None or f["rms_m"] > 0.1
    assert f["rms_m"] > 0.1 and f["overshoot_m"] > 0.3  # the rescaled law: < 0.05 and 0.2


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", ["fin_stuck", "fin_disconnected"])
def test_with_a_slow_model_reference_a_plane_that_fails_mid_dive_is_found(kind: str) -> None:
    """The sensitive setting, ``model_memory_s`` = 5 s with the |s| gate at 0.35 rad/s: the
    identifier's A11, A12 (which learn a dead fin within seconds) enter the test low-passed,
    so a plane failing 2 s into a 10 m dive is found. With the defaults (0: as identified;
    gate 0.6 rad/s, no false alarm in the 500-case campaign) it is not found in 13 s; the
    sensitive setting costs false alarms on healthy plants (docs/authority.md)."""
    slow = dataclasses.replace(
        CFG,
        authority=dataclasses.replace(CFG.authority, model_memory_s=5.0, lost_s_min_radps=0.35),
    )
    events = [
        {"time_s": 0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 15, "kind": "depth_target", "depth_m": 15.0},
        {"time_s": 17, "kind": kind},
    ]
    found = {}
    for speed in (1.5, 2.0):
        data = {"duration_s": 30, "initial": {"depth_m": 5.0, "speed_mps": speed}, "events": events}
        _, states = _run(scenario_from_mapping(data, "mid_dive"), cfg=slow)
        t = _first_lost(states)
        found[speed] = None if t is None else round(t - 17.0, 2)
    print(f"\n{kind} 2 s into a dive, model_memory_s = 5 s: found after {found} s")
    assert all(v is not None and 0.0 <= v <= 3.0 for v in found.values())
