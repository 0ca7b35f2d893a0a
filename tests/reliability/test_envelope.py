"""The envelope and the estimator, in lockstep against auv-sitl.

- max depth: beyond ``failsafe.max_depth_m`` the safe position (nose-up) until back inside;
- max pitch: beyond ``failsafe.max_pitch_rad`` the safe position until back inside;
- the surface envelope: the controller never aims above ``failsafe.min_depth_m`` and never
  commands a climb while the vehicle is shallower than it;
- identifier divergence: estimates beyond their bounds fall back to the nominal model, with
  a STATUSTEXT on the wire, and the depth stays held.
"""

from __future__ import annotations

import math
from itertools import pairwise

import pytest

from autopilot.link import mavlink
from tests.support.flight import LIMIT_RAD, commands_out_of_limits, row_summary

PERIOD_S = 0.05

NOSE_UP_RAD = -math.radians(5.0)


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_beyond_the_depth_envelope_the_fin_is_nose_up_until_back_inside(rig, reliability) -> None:
    """Holding 7.5 m under an 8 m envelope, the vehicle is pushed to 8.6 m: the safe
    position (nose-up) until it is back inside, then control again."""
    body = """\
initial: {depth_m: 7.5, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 7.5}
  - {time_s: 6.0, kind: displace_depth, delta_m: 1.1}
"""
    cfg = {
        "target_depth_m": 7.5,
        "failsafe": {"max_depth_m": 8.0, "safe_mode": "nose_up"},
        "gcs": {"target_max_m": 8.0},
    }
    rows, truth, stats, _, _ = rig.fly(body, 16.0, cfg, "maxdepth")
    t_ev = 6.0
    bad = [r for r in rows if r["t_s"] > t_ev and "envelope" in r["failsafe_reason"]]
    assert bad, row_summary(rows)
    to_safe = bad[0]["t_s"] - t_ev
    t_inside = next(r["t_s"] for r in truth if r["t_s"] > t_ev + 0.1 and r["depth_m"] <= 8.0)
    back = next(r for r in rows if r["t_s"] > bad[0]["t_s"] and r["mode"] == "control")
    deepest = max(r["depth_m"] for r in truth)
    ool = commands_out_of_limits(rows, truth)
    confirm = 3  # telemetry.depth_spike_confirm: a one-frame 1.1 m jump is first held back
    reliability.add(
        "envelope: max depth 8 m",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=ool == 0 and stats["lockstep_timeouts"] == 0,
        commands_out_of_limits=ool,
        note=f"safe {to_safe:.2f}s after the push to 8.6 m, back inside after "
        f"{t_inside - t_ev:.2f}s, control {back['t_s'] - t_inside:.2f}s later, "
        f"deepest {deepest:.2f} m",
    )
    assert to_safe <= (confirm + 1) * PERIOD_S + 1e-6, row_summary(rows)
    assert all(r["elevator_cmd_rad"] == pytest.approx(NOSE_UP_RAD) for r in bad)
    # never a control output while measured beyond the envelope
    assert all(r["mode"] == "failsafe" for r in rows if r["depth_m"] > 8.0), row_summary(rows)
    assert back["t_s"] - t_inside <= 3 * PERIOD_S + 0.05, row_summary(rows)
    assert deepest < 8.7 and ool == 0
    tail = [r for r in rows if r["t_s"] > 14.0]
    assert all(r["mode"] == "control" for r in tail) and all(r["depth_m"] < 8.0 for r in tail)


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_beyond_the_pitch_envelope_the_fin_is_at_trim_until_back_inside(rig, reliability) -> None:
    """Starting pitched 35 deg nose-up under a 25 deg envelope: the safe position (trim)
    until the pitch is inside, then control; never a control output while beyond (every
    episode), and settled inside by the end."""
    body = """\
initial: {depth_m: 5.0, pitch_deg: 35.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""
    cfg = {
        "target_depth_m": 5.0,
        "failsafe": {"max_pitch_deg": 25.0, "safe_mode": "trim"},
        "control": {"governor": {"theta_max_deg": 15.0}},  # must be inside the envelope
    }
    rows, truth, stats, _, _ = rig.fly(body, 24.0, cfg, "maxpitch")
    lim = math.radians(25.0)
    bad = [r for r in rows if "envelope" in r["failsafe_reason"]]
    assert bad, row_summary(rows)
    t_inside = next(r["t_s"] for r in truth if abs(r["pitch_rad"]) <= lim)
    back = next(r for r in rows if r["mode"] == "control")
    after = [r for r in truth if r["t_s"] > back["t_s"]]
    worst_after = max(abs(r["pitch_rad"]) for r in after)
    flags = [False] + ["envelope" in r["failsafe_reason"] for r in rows]
    entries = sum(1 for a, b in pairwise(flags) if b and not a)
    tail = [r for r in rows if r["t_s"] > 20.0]
    ool = commands_out_of_limits(rows, truth)
    reliability.add(
        "envelope: max pitch 25 deg",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=ool == 0 and stats["lockstep_timeouts"] == 0,
        commands_out_of_limits=ool,
        note=f"safe from the start at 35 deg, inside after {t_inside:.2f}s, control "
        f"{back['t_s'] - t_inside:.2f}s later; {entries} envelope episodes, worst pitch "
        f"afterwards {math.degrees(worst_after):.0f} deg (recovery from 1.2 m above the "
        "reference: the surface's pitch demand is bounded by the governor limit)",
    )
    # once control is back, the recovery stays inside the pitch envelope (+2 deg of swing)
    assert worst_after <= lim + math.radians(2.0), math.degrees(worst_after)
    assert all(r["elevator_cmd_rad"] == 0.0 for r in bad)
    assert all(r["mode"] == "failsafe" for r in rows if abs(r["pitch_rad"]) > lim)
    assert back["t_s"] - t_inside <= 4 * PERIOD_S + 0.05, row_summary(rows)
    assert ool == 0
    # settled inside the envelope, under control, by the end
    assert tail and all(r["mode"] == "control" and abs(r["pitch_rad"]) < lim for r in tail)


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_surface_envelope_never_climbs_above_the_floor(rig, reliability) -> None:
    """A target at the surface (0 m) on a buoyant vehicle (+4 N) starting at 1.5 m: the
    controller aims at min_depth_m (0.5 m), never commands a climb (nose-up fin while
    pitched nose-up) while shallower, and the vehicle does not broach."""
    body = """\
initial: {depth_m: 1.5, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 0.0}
  - {time_s: 0.0, kind: buoyancy, net_buoyancy_n: 4.0}
"""
    cfg = {"target_depth_m": 0.0, "failsafe": {"min_depth_m": 0.5}}
    rows, truth, _, svc, texts = rig.fly(body, 40.0, cfg, "surface", tap=True)
    shallow = [r for r in rows if r["mode"] == "control" and r["depth_m"] < 0.5]
    climbs = [r for r in shallow if r["elevator_cmd_rad"] < 0.0 and r["pitch_rad"] > 0.0]
    tail = [r["depth_m"] for r in truth if r["t_s"] > 30.0]
    mean_tail = sum(tail) / len(tail)
    shallowest = min(r["depth_m"] for r in truth)
    ool = commands_out_of_limits(rows, truth)
    counters = rig.service_counters(svc)
    reliability.add(
        "envelope: surface floor 0.5 m",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=not climbs and shallowest > 0.0 and ool == 0,
        commands_out_of_limits=ool,
        note=f"{len(shallow)} ticks shallower than 0.5 m, {len(climbs)} climb commands; "
        f"held {mean_tail:.2f} m, shallowest {shallowest:.2f} m; "
        f"{counters['service'].get('surface_no_climb', 0)} nose-up commands trimmed",
    )
    assert "surface envelope" in "".join(texts), texts
    assert not climbs, row_summary(rows)
    assert shallowest > 0.1, row_summary(rows)
    assert 0.35 < mean_tail < 0.75, row_summary(rows)
    assert ool == 0


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_identifier_divergence_falls_back_to_the_nominal_model(rig, reliability) -> None:
    """Fin effectiveness x4 at 6 s (coefficients scaled, added mass not: |beta| 1.7 ->
    6.6 /s^2) against an estimate bound of 2.2 /s^2, with depth steps for excitation: the
    identifier's estimates leave their bounds, the controller falls back to the nominal
    model, a STATUSTEXT says so, and the depth is still held."""
    body = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 6.0, kind: scale_coefficients, factor: 4.0, added_mass: false}
  - {time_s: 6.0, kind: depth_target, depth_m: 7.0}
  - {time_s: 16.0, kind: depth_target, depth_m: 5.0}
"""
    cfg = {
        "target_depth_m": 5.0,
        "control": {
            "controller": "asmc",
            # the covariance restart (docs/control.md section 2): fallback ~10 s after the
            # change instead of ~27 s; the 3-parameter regression cannot see the change
            # beyond the bound within 5 s (its effective fin stays under 2.2 /s^2 that long)
            "identifier": {"alpha_abs_max_per_s2": 2.2, "restart_correlation": 0.5},
        },
    }
    rows, truth, _, _, texts = rig.fly(body, 40.0, cfg, "diverge", tap=True)
    before = [r for r in rows if 2.0 < r["t_s"] < 6.0]
    fb = [r for r in rows if r["t_s"] > 6.0 and r["fallback"]]
    assert before and not any(r["fallback"] for r in before), row_summary(rows)
    assert fb, row_summary(rows)
    t_fb = fb[0]["t_s"] - 6.0
    true_beta = next(r["beta"] for r in truth if r["t_s"] > 6.5)
    tail = [r for r in truth if r["t_s"] > 32.0]
    held = max(abs(r["depth_m"] - 5.0) for r in tail)
    ool = commands_out_of_limits(rows, truth)
    said = [t for t in texts if "fallback" in t.lower()]
    reliability.add(
        "estimator: divergence -> nominal model",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=bool(said) and held < 0.1 and ool == 0,
        commands_out_of_limits=ool,
        note=f"true beta {true_beta:.1f} /s^2 vs bound 2.2: fallback {t_fb:.2f}s after the "
        f"change ({len(fb)} ticks on nominal), depth then within {held:.3f} m",
    )
    assert said, texts
    assert t_fb <= 12.0, row_summary(rows)
    changes = [(r["t_s"], r["identifier_change"]) for r in rows if r["identifier_change"]]
    assert changes and changes[0][1] == "fallback"  # the time of the change, in the record
    assert all(r["mode"] == "control" for r in rows if r["t_s"] > 2.0), row_summary(rows)
    assert held < 0.1 and ool == 0
    assert mavlink  # STATUSTEXT decoded with this dialect


class _Fixed:
    """A controller stand-in that always asks for ``out_rad`` and remembers its targets."""

    name = "asmc"

    def __init__(self, out_rad: float) -> None:
        self.out_rad = out_rad
        self.targets: list[float] = []

    def reset(self) -> None: ...

    def reconfigure(self, cfg) -> None: ...

    def step(self, meas, target_depth_m: float, dt_s: float) -> float:
        self.targets.append(target_depth_m)
        return self.out_rad

    def status(self):
        from autopilot.control.types import ControlStatus

        return ControlStatus(controller=self.name, elevator_cmd_rad=self.out_rad)


@pytest.mark.parametrize(
    ("depth_m", "pitch_rad", "asked", "sent"),
    [
        (0.3, 0.10, -0.2, 0.0),  # shallow, nose-up, asks to climb more: trim
        (0.3, -0.10, -0.2, -0.2),  # shallow, nose-down: nose-up fin levels it, allowed
        (0.3, 0.10, 0.2, 0.2),  # shallow, asks to dive: allowed
        (2.0, 0.10, -0.2, -0.2),  # below the floor: anything
    ],
)
def test_near_the_surface_the_target_is_raised_and_a_nose_up_climb_is_trim(
    depth_m, pitch_rad, asked, sent
) -> None:
    """The tick in-process: the target handed to the controller is raised to the floor, and
    a climb command above the floor while nose-up becomes trim (counted)."""
    from autopilot import config as config_mod
    from autopilot.clock import Tick
    from autopilot.service import Service
    from auv_common.pressure import depth_to_press_hpa

    cfg = config_mod.from_mapping(
        {"clock": "vehicle", "target_depth_m": 0.0, "failsafe": {"resume_ticks": 1},
         "telemetry": {"surface_pa": 101325.0, "spec_grav": 1.0}}  # what the frames below use
    )  # fmt: skip
    ctrl = _Fixed(asked)
    svc = Service(cfg, controller_factory=lambda c, n: ctrl)
    angles: list[float] = []

    class Out:
        limit_rad = LIMIT_RAD

        def command(self, angle_rad: float):
            from autopilot.output import Sent

            angles.append(angle_rad)
            return Sent(angle_rad, 1500.0)

    svc.pilot.output = Out()
    enc = mavlink.MAVLink(None, 1, 1)

    def decoded(m):
        return mavlink.MAVLink(None, 0, 0).decode(bytearray(m.pack(enc)))

    for k in range(3):
        ms = 50 * k
        p = depth_to_press_hpa(depth_m + 0.001 * k, 101325.0, 1.0)
        for m in (
            mavlink.MAVLink_attitude_message(ms, 0, pitch_rad + 1e-4 * k, 0, 0, 0.01 * k, 0),
            mavlink.MAVLink_scaled_pressure2_message(ms, p, 0, 2000, 0),
        ):
            svc.dispatch(decoded(m), ms / 1000.0)
        svc.tick(Tick(k, ms / 1000.0, 0.05, 0.0, vehicle_ms=ms))
    assert svc.mode == "control" and ctrl.targets and set(ctrl.targets) == {0.5}
    assert angles[-1] == pytest.approx(sent)
    assert (svc.stats["surface_no_climb"] > 0) == (sent != asked)


def test_governor_pitch_limit_must_be_inside_the_pitch_envelope() -> None:
    """Found with the max-pitch test: an envelope tighter than the reference governor's pitch
    limit (30 deg by default) lets the controller's own reference lead out of it. Refused,
    in the file and over PARAM_SET (the same check), naming the key and the bound."""
    from autopilot import config as config_mod
    from auv_common.settings import ConfigError

    with pytest.raises(ConfigError) as exc:
        config_mod.from_mapping({"failsafe": {"max_pitch_deg": 20.0}}, "x.yaml")
    text = str(exc.value)
    assert "control.governor.theta_max_rad" in text and "failsafe.max_pitch_rad" in text
    ok = config_mod.from_mapping(
        {"failsafe": {"max_pitch_deg": 20.0}, "control": {"governor": {"theta_max_deg": 15.0}}}
    )
    assert ok.control.governor.theta_max_rad < ok.failsafe.max_pitch_rad
