"""Closed loop in-process on the SITL plant (no MAVLink): the fair spec, baselines beside it.

The paper's scenario (auv_lab.closed_loop.paper_scenario = config/scenarios/paper.yaml):
10 m step from the surface at 1.5 m/s, sensor noise, +2 N net buoyancy, 0.1 m/s
downward current, then every hydrodynamic coefficient x1.25 plus a 0.5 m depth
displacement. The spec is the fair per-plant spec of auv_lab.spec (docs/campaigns.md):
on the nominal plant the bound is T = 10 / (1.5 sin 30 deg + 0.1) = 11.8 s, the settling
limit 1.35 T = 15.9 s and the events stay at 24.9 s (the paper's 25 s). Metrics are computed by
auv_lab.metrics on the measured depth, as on a service flight record.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_common.settings import replace_path
from auv_lab.campaign.case import run_case
from auv_lab.campaign.config import load_campaign
from auv_lab.campaign.results import as_cells, summarize
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from auv_lab.metrics import Metrics
from auv_lab.spec import Spec, fair_case
from sitl.scenario import load_scenario, scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")
CFG = ControlConfig()


SPEC = Spec()
#: The paper scenario with its events moved for the nominal plant, and that plant's spec.
FAIR_PAPER, PAPER_SPEC = fair_case(
    paper_scenario(), VEHICLE.plant, CFG.governor.theta_max_rad, SPEC
)


def run(name: str, cfg: ControlConfig = CFG, seed: int = 1, tick_hz: float = 20.0, **kw):
    plant = kw.get("plant", VEHICLE.plant)
    scenario = kw.get("scenario", FAIR_PAPER)
    res = run_closed_loop(
        make_controller(cfg, name), plant, VEHICLE.sensors, scenario, seed, tick_hz
    )
    return res, SPEC.metrics(res.columns, res.event_times_s)


def failed(m: Metrics) -> list[str]:
    """The fair spec's criteria this run fails on the nominal paper plant."""
    return [k for k, ok in PAPER_SPEC.judge(m).items() if not ok]


KEYS = (
    ("settling_time_s", "settle s"),
    ("overshoot_m", "overshoot m"),
    ("steady_rms_before_m", "ss<25s m"),
    ("steady_rms_final_m", "ss end m"),
    ("recovery_time_s", "recover s"),
    ("iae_m_s", "IAE m s"),
    ("elevator_tv_radps", "TV rad/s"),
    ("peak_elevator_rad", "peak fin"),
    ("peak_pitch_rad", "peak pitch"),
    ("pred_error_rms", "pred err"),
)


def table(rows: dict[str, Metrics]) -> str:
    head = f"{'':12s}" + "".join(f"{n:>12s}" for n in rows)
    lines = [head]
    for key, label in KEYS:
        lines.append(f"{label:12s}" + "".join(f"{getattr(m, key):12.3f}" for m in rows.values()))
    return "\n".join(lines)


def test_scenario_file_is_the_restated_paper_scenario() -> None:
    on_disk = load_scenario(ROOT / "config" / "scenarios" / "paper.yaml")
    here = paper_scenario()
    assert [(e.time_s, e.kind, dict(e.params)) for e in on_disk.events] == [
        (e.time_s, e.kind, dict(e.params)) for e in here.events
    ]
    assert on_disk.duration_s == here.duration_s and on_disk.noise


def test_adaptive_smc_meets_the_spec_on_the_paper_scenario_beside_the_baselines() -> None:
    results = {name: run(name)[1] for name in ("asmc", "smc", "pid")}
    print(
        f"\npaper scenario, 20 Hz, seed 1; bound T = {PAPER_SPEC.settling_bound_s:.2f} s, "
        f"limit {PAPER_SPEC.settling_limit_s:.2f} s, events at {PAPER_SPEC.event_time_s:.2f} s"
    )
    print(table(results))
    m = results["asmc"]
    assert failed(m) == []
    assert m.peak_elevator_rad <= CFG.law.elevator_limit_rad
    assert m.pred_error_rms < 0.02  # rad/s, one-step pitch-rate prediction
    # the PID behind the same governor, with gains from the model, meets it too (recorded)
    assert failed(results["pid"]) == []


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_adaptive_smc_meets_the_spec_for_other_noise_seeds(seed: int) -> None:
    _, m = run("asmc", seed=seed)
    assert failed(m) == [], m


@pytest.mark.parametrize("tick_hz", [10.0, 25.0, 50.0])
def test_design_degrades_gracefully_from_10_to_50_hz(tick_hz: float) -> None:
    _, m = run("asmc", tick_hz=tick_hz)
    print(f"\n{tick_hz:.0f} Hz: " + ", ".join(f"{k}={getattr(m, k):.3f}" for k, _ in KEYS))
    assert set(failed(m)) <= {"steady_before"}, failed(m)


@pytest.mark.parametrize(("tick_hz", "bound"), [(20.0, 0.4), (50.0, 0.8)])
def test_adaptive_smc_elevator_chatter_is_bounded(tick_hz: float, bound: float) -> None:
    _, m = run("asmc", tick_hz=tick_hz)
    _, smc = run("smc", tick_hz=tick_hz)
    print(
        f"\n{tick_hz:.0f} Hz elevator TV: asmc {m.elevator_tv_radps:.3f}, "
        f"smc {smc.elevator_tv_radps:.3f} rad/s (bound {bound})"
    )
    assert m.elevator_tv_radps <= bound  # 20 Hz: 0.36, 50 Hz: 0.38 (were 1.11, 2.76)
    assert smc.elevator_tv_radps <= bound
    assert failed(m) == []


def test_chatter_is_sensor_noise_through_the_law_and_the_observers_remove_most_of_it() -> None:
    """Noise-free, the manoeuvre itself needs ~0.07 rad/s; the rest is noise through the law.

    Law fed raw pitch and pitch rate (pitch observer off) and untuned gains: about 1.1
    rad/s at 20 Hz and 2.8 at 50 Hz (per-sample noise, so it grows with the rate).
    """
    _, clean = run("asmc", scenario=paper_scenario(noise=False))
    raw = CFG
    for key, value in (
        ("observer.pitch_enabled", False),
        ("observer.bandwidth_radps", 2.0),
        ("law.boundary_layer_radps", 0.16),
        ("governor.depth_time_constant_s", 3.0),
    ):
        raw = replace_path(raw, key, value)
    tv = {hz: run("asmc", cfg=raw, tick_hz=hz)[1].elevator_tv_radps for hz in (20.0, 50.0)}
    _, now = run("asmc")
    print(
        f"\nelevator TV: noise-free {clean.elevator_tv_radps:.3f}; raw samples and untuned gains "
        f"{tv[20.0]:.2f} (20 Hz) {tv[50.0]:.2f} (50 Hz); now {now.elevator_tv_radps:.3f} rad/s"
    )
    assert clean.elevator_tv_radps < 0.1
    assert tv[20.0] > 1.0 and tv[50.0] > 2.0 * tv[20.0]
    # 0.39 against 1.12: the 5 s identifier memory (docs/control.md section 2) adds 10 %
    assert now.elevator_tv_radps < tv[20.0] / 2.5 and now.elevator_tv_radps < 0.4


def test_offset_from_buoyancy_and_current_is_removed_by_the_integral() -> None:
    _, with_integral = run("asmc")
    no_int = replace_path(CFG, "surface.integral", False)
    no_learning = replace_path(no_int, "observer.cruise_drift_time_s", 0.0)
    res, without = run("asmc", cfg=no_learning)
    tail = res.columns["true_depth_m"][-60:] - 10.0
    res_learnt, _ = run("asmc", cfg=no_int)
    tail_learnt = res_learnt.columns["true_depth_m"][-60:] - 10.0
    print(
        f"\nfinal offset without integral: {tail.mean():+.3f} m; with the cruise drift "
        f"learning alone {tail_learnt.mean():+.3f} m; "
        f"steady RMS with {with_integral.steady_rms_final_m:.3f} m"
    )
    # the 0.1 m/s current and +2 N leave an offset: +0.17 m with the small-angle reference,
    # +0.10 m now that the drift estimate sets the reference pitch (docs/control.md section 5)
    assert abs(tail.mean()) > 0.08
    assert without.steady_rms_final_m > 0.1
    # the drift learnt in the dive's cruise (docs/control.md section 5) takes most of it,
    # not all: +0.03 m
    assert 0.01 < abs(tail_learnt.mean()) < abs(tail.mean()) / 2
    assert with_integral.steady_rms_final_m <= 0.05


def test_paper_fixed_surface_as_printed_does_not_hold_depth() -> None:
    paper = replace_path(CFG, "surface.design", "paper")
    # the leash would drag the reference along with the drifting vehicle: off, so that
    # what is shown is the surface alone
    paper = replace_path(paper, "governor.leash_m", 0.0)
    res, m = run("asmc", cfg=paper)
    err_end = res.columns["true_depth_m"][-1] - 10.0
    print(
        f"\npaper G = [1, 0.15, 0.0001]: overshoot {m.overshoot_m:.2f} m, final error "
        f"{err_end:+.2f} m, recovery {m.recovery_time_s}"
    )
    # g3 = 1e-4 > 0: depth is (slowly unstably) uncontrolled, the current carries it away
    assert abs(err_end) > 2.0
    assert math.isnan(m.recovery_time_s)


def monte_carlo(n: int) -> dict[str, list[dict]]:
    """The shipped Monte Carlo campaign (config/campaigns/monte-carlo.yaml), its first
    ``n`` cases run serially here with the campaign's own case code (auv_lab.campaign)."""
    campaign = load_campaign(ROOT / "config" / "campaigns" / "monte-carlo.yaml")
    rows = [row for i in range(n) for row in run_case(campaign, i)]
    by_name = {c: [r for r in rows if r["controller"] == c] for c in campaign.controllers}
    print(f"\nMonte Carlo: {n} plants of {campaign.name} (seed {campaign.seed}), fair spec")
    print(f"{'controller':12s}{'meets spec':>12s}{'u0<1.25':>12s}{'u0>=1.25':>12s}{'errors':>8s}")
    for name, mine in by_name.items():
        slow = [r["passed"] for r in mine if r["speed_mps"] < 1.25]
        fast = [r["passed"] for r in mine if r["speed_mps"] >= 1.25]
        share = sum(r["passed"] for r in mine) / n
        errors = sum(bool(r["error"]) for r in mine)
        print(
            f"{name:12s}{share:12.0%}{sum(slow) / max(1, len(slow)):12.0%}"
            f"{sum(fast) / max(1, len(fast)):12.0%}{errors:8d}"
        )
    return by_name


@pytest.mark.slow
def test_monte_carlo_share_of_plants_meeting_the_spec() -> None:
    out = monte_carlo(50)
    rows = [r for mine in out.values() for r in mine]
    summary = summarize(as_cells(rows), list(out))
    share = {k: v["share"] for k, v in summary.items()}
    assert all(r["error"] == "" for r in rows)
    assert share["asmc"] >= 0.5
    assert share["asmc"] >= share["smc"]
    assert share["asmc"] > share["pid"]


def test_a_displacement_toward_the_target_in_the_cruise_is_not_learnt_as_drift() -> None:
    """The cruise drift learning (docs/control.md section 5) takes the vehicle's lead over
    its reference as drift; a 0.5 m displacement toward the target in the cruise of a 20 m
    dive was read as 0.54 m/s of drift (the learnt drift is otherwise 0.06-0.08 m/s here).
    The observer's jump gate now stops the learning on that tick, and a lead is learnt only
    up to what the pitch-limited rate covers in one tick."""

    def dive(delta_m: float) -> tuple[float, float]:
        events = [
            {"time_s": 0.0, "kind": "depth_target", "depth_m": 20.0},
            {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
            {"time_s": 6.0, "kind": "displace_depth", "delta_m": delta_m},
        ]
        scenario = scenario_from_mapping(
            {
                "name": "cruise-jump",
                "duration_s": 45.0,
                "noise": True,
                "initial": {"depth_m": 0.0, "pitch_rad": 0.0, "speed_mps": 1.5},
                "events": events,
            },
            "<test>",
        )
        res, _ = run("asmc", scenario=scenario)
        return float(max(res.columns["drift_mps"])), float(max(res.columns["true_depth_m"])) - 20.0

    drift_05, overshoot_05 = dive(0.5)
    drift_02, overshoot_02 = dive(0.2)  # below the 0.25 m gate: only the cap holds it
    print(
        f"\npeak learnt drift: 0.5 m jump {drift_05:.3f} m/s, 0.2 m jump {drift_02:.3f} m/s; "
        f"overshoot {overshoot_05:.3f} / {overshoot_02:.3f} m"
    )
    assert drift_05 < 0.1  # 0.078
    assert drift_02 < 0.25  # 0.196: a 0.2 m step still reads as drift for a while
    assert max(overshoot_05, overshoot_02) <= 0.2
