"""Faults injected through auv-sitl scenario events, with figures.

Telemetry dropout of each source and of all, a frozen (stale but repeating) sensor, single-
sample depth spikes, link loss and return, a SITL (vehicle) restart and a service restart
mid-run. Each test measures the time to the safe position, the time to resume control and
the depth excursion from the flight record and the SITL's ground truth, reports them to the
``reliability`` fixture and asserts them.
"""

from __future__ import annotations

import math
import os
import signal
import time
from itertools import pairwise

import pytest

from autopilot.config import TelemetryConfig
from autopilot.link import mavlink
from autopilot.telemetry import Telemetry
from auv_common.pressure import depth_to_press_hpa
from auv_common.pwm import PwmMap
from tests.support.flight import commands_out_of_limits, row_summary

PERIOD_S = 0.05  # 20 Hz tick and SITL frame
STALE_S = 0.5
RESUME_TICKS = 2

NOSE_UP_RAD = -math.radians(5.0)

HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""

BASE = {
    "target_depth_m": 5.0,
    "failsafe": {"stale_s": STALE_S, "safe_mode": "nose_up", "resume_ticks": RESUME_TICKS},
}


def _cfg(**sections) -> dict:
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    for k, v in sections.items():
        cfg.setdefault(k, {}).update(v)
    return cfg


def _window(rows, t0: float, t1: float):
    return [r for r in rows if t0 <= r["t_s"] < t1]


def _episode(rows, t_on: float, dur: float) -> tuple[dict, dict, float, float]:
    """The failsafe episode of a fault from ``t_on`` for ``dur`` s: control before it
    (asserted), then (first failsafe row, first control row after it, seconds from the
    fault's start to the first, seconds from its end to the second)."""
    before = _window(rows, 2.0, t_on)
    assert before and all(r["mode"] == "control" for r in before), row_summary(rows)
    first_safe = next(r for r in rows if r["t_s"] > t_on and r["mode"] == "failsafe")
    back = next(r for r in rows if r["t_s"] > first_safe["t_s"] and r["mode"] == "control")
    return first_safe, back, first_safe["t_s"] - t_on, back["t_s"] - (t_on + dur)


# ------------------------------------------------------------------------ dropouts


@pytest.mark.e2e
@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("sensor", "code"), [("depth", "depth"), ("attitude", "pitch"), ("all", "depth")]
)
def test_dropout_goes_safe_then_resumes(rig, reliability, sensor: str, code: str) -> None:
    t_on, dur = 6.0, 2.0
    events = f"  - {{time_s: {t_on}, kind: sensor_dropout, sensor: {sensor}, duration_s: {dur}}}\n"
    rows, truth, stats, _, _ = rig.fly(HOLD + events, 14.0, _cfg(), f"dropout-{sensor}")
    first_safe, back, to_safe, to_resume = _episode(rows, t_on, dur)
    during = _window(rows, first_safe["t_s"], back["t_s"])
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth if r["t_s"] > 2.0)
    ool = commands_out_of_limits(rows, truth)
    reliability.add(
        f"fault: {sensor} dropout {dur:g}s",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=stats["lockstep_timeouts"] == 0 and ool == 0,
        commands_out_of_limits=ool,
        note=f"safe after {to_safe:.2f}s, resumed {to_resume:.2f}s after data, "
        f"depth within {excursion:.2f} m",
    )
    # safe within stale_s + one tick, stale reason naming the source, the safe angle held
    assert to_safe <= STALE_S + PERIOD_S + 1e-6, row_summary(rows)
    assert f"stale_{code}" in first_safe["failsafe_reason"] or code in first_safe["failsafe_reason"]
    assert during and all(r["elevator_cmd_rad"] == pytest.approx(NOSE_UP_RAD) for r in during)
    # resumes after resume_ticks good ticks once data is back, and stays in control
    assert 0 < to_resume <= (RESUME_TICKS + 1) * PERIOD_S + 1e-6, row_summary(rows)
    assert all(r["mode"] == "control" for r in rows if r["t_s"] > back["t_s"]), row_summary(rows)
    assert excursion < 0.5 and ool == 0 and stats["lockstep_timeouts"] == 0


# -------------------------------------------------------------------------- frozen


@pytest.mark.e2e
@pytest.mark.timeout(60)
@pytest.mark.parametrize(("sensor", "code"), [("depth", "depth"), ("attitude", "pitch")])
def test_frozen_sensor_is_detected(rig, reliability, sensor: str, code: str) -> None:
    """The SITL repeats the last reading bit for bit (a stuck sensor): after
    ``frozen_samples`` identical readings the service goes safe; it resumes when the value
    moves again."""
    n, t_on, dur = 20, 6.0, 4.0
    events = f"  - {{time_s: {t_on}, kind: sensor_freeze, sensor: {sensor}, duration_s: {dur}}}\n"
    cfg = _cfg(telemetry={"frozen_samples": n})
    rows, truth, stats, svc, _ = rig.fly(HOLD + events, 16.0, cfg, f"freeze-{sensor}")
    first_safe, back, to_safe, to_resume = _episode(rows, t_on, dur)
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth if r["t_s"] > 2.0)
    blind = max(abs(r["depth_m"] - 5.0) for r in truth if t_on <= r["t_s"] <= t_on + to_safe)
    ool = commands_out_of_limits(rows, truth)
    counters = rig.service_counters(svc)
    frozen = sum(v for k, v in counters["telemetry_rejected"].items() if k.startswith("frozen"))
    reliability.add(
        f"fault: {sensor} frozen {dur:g}s",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=stats["lockstep_timeouts"] == 0 and ool == 0,
        commands_out_of_limits=ool,
        note=f"detected after {to_safe:.2f}s ({n} identical readings), resumed "
        f"{to_resume:.2f}s after it moved; depth within {blind:.2f} m until detected, "
        f"{excursion:.2f} m overall (nose-up safe position rises)",
    )
    # detected on the n-th identical reading: the first repeat is at t_on + one frame
    assert to_safe <= n * PERIOD_S + PERIOD_S + 1e-6, row_summary(rows)
    assert "frozen" in first_safe["failsafe_reason"] and code in first_safe["failsafe_reason"]
    assert frozen >= 1
    assert 0 < to_resume <= (RESUME_TICKS + 1) * PERIOD_S + 1e-6, row_summary(rows)
    assert all(r["mode"] == "control" for r in rows if r["t_s"] > back["t_s"]), row_summary(rows)
    # blind on a stuck sensor only until detection; then the safe position (nose-up: the
    # vehicle rises for the rest of the freeze, never dives)
    assert blind < 0.3 and excursion < 1.5 and ool == 0
    assert min(r["depth_m"] for r in truth if r["t_s"] > t_on) > 5.0 - 1.5


def _decoded(msg, sysid=1, compid=1):
    buf = msg.pack(mavlink.MAVLink(None, sysid, compid))
    return mavlink.MAVLink(None, 0, 0).decode(bytearray(buf))


def test_frozen_detector_counts_identical_readings_and_can_be_off() -> None:
    for n, expect_frozen in ((5, True), (0, False)):
        t = Telemetry(TelemetryConfig(frozen_samples=n), PwmMap(), 1, 1)
        for k in range(8):
            t.handle(_decoded(mavlink.MAVLink_attitude_message(k * 20, 0, 0.1, 0, 0, 0.2, 0)), 0)
        assert (not t.pitch.valid) == expect_frozen
        if expect_frozen:
            assert t.pitch.reason.startswith("frozen") and t.rejected["frozen_pitch"] == 4
        # a moving value is valid again at once
        t.handle(_decoded(mavlink.MAVLink_attitude_message(200, 0, 0.1001, 0, 0, 0.2001, 0)), 0)
        assert t.pitch.valid and t.pitch_rate.valid


# --------------------------------------------------------------------- depth spikes


def _kick(rows, t: float) -> float:
    """Largest elevator change between two ticks in the half second from ``t``."""
    w = _window(rows, t - PERIOD_S, t + 0.5)
    return max(abs(b["elevator_cmd_rad"] - a["elevator_cmd_rad"]) for a, b in pairwise(w))


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_single_sample_depth_spikes_do_not_kick_the_fin(rig, reliability) -> None:
    spikes = ((8.0, 4.0), (10.0, -3.0), (12.0, 1.5))
    events = "".join(
        f"  - {{time_s: {t}, kind: sensor_glitch, sensor: depth, magnitude: {m}}}\n"
        for t, m in spikes
    )
    out = {}
    for gate in (0.5, 0.0):
        cfg = _cfg(telemetry={"depth_spike_m": gate})
        rows, truth, stats, svc, _ = rig.fly(HOLD + events, 14.0, cfg, f"spike-{gate:g}")
        quiet = max(_kick(rows, t) for t in (4.0, 5.0, 6.0))
        kicks = [_kick(rows, t) for t, _ in spikes]
        counters = rig.service_counters(svc)
        out[gate] = (rows, truth, quiet, kicks, counters["telemetry_rejected"], stats)
    rows, truth, quiet, kicks, rejected, stats = out[0.5]
    _, _, quiet_off, kicks_off, _, _ = out[0.0]
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth if r["t_s"] > 2.0)
    ool = commands_out_of_limits(rows, truth)
    reliability.add(
        "fault: depth spikes (3 single samples)",
        inputs_tried=len(rows),
        faults_injected=len(spikes),
        survived=ool == 0 and stats["lockstep_timeouts"] == 0,
        commands_out_of_limits=ool,
        note=f"fin step at a spike {math.degrees(max(kicks)):.2f} deg with the gate "
        f"(quiet {math.degrees(quiet):.2f}), {math.degrees(max(kicks_off)):.1f} deg without; "
        f"{rejected.get('depth_spike', 0)} held back",
    )
    # with the gate: every spike held back, never a failsafe, the fin as calm as in a quiet
    # stretch; without it the same spikes kick the fin hard (the test does see them)
    assert rejected.get("depth_spike", 0) == len(spikes), rejected
    assert all(r["mode"] == "control" for r in rows if r["t_s"] > 2.0), row_summary(rows)
    assert max(kicks) <= 1.5 * quiet + math.radians(0.2), (kicks, quiet)
    assert max(kicks_off) > math.radians(5.0) > 3 * max(kicks), (kicks_off, kicks, quiet_off)
    assert excursion < 0.2 and ool == 0


def test_spike_gate_accepts_a_confirmed_step_and_passes_slow_motion() -> None:
    cfg = TelemetryConfig(depth_spike_m=0.5, depth_rate_max_mps=3.0, depth_spike_confirm=3)
    t = Telemetry(cfg, PwmMap(), 1, 1)

    def depth(ms: int, d: float) -> float:
        ref = t.depth_ref  # the pinned or standard reference a Telemetry alone decodes with
        p = depth_to_press_hpa(d, ref.surface_pa, ref.spec_grav)
        t.handle(_decoded(mavlink.MAVLink_scaled_pressure2_message(ms, p, 0, 0, 0)), ms / 1000)
        return t.depth.value

    assert depth(0, 5.0) == pytest.approx(5.0, abs=1e-3)
    assert depth(50, 9.0) == pytest.approx(5.0, abs=1e-3)  # a spike: held back
    assert depth(100, 5.05) == pytest.approx(5.05, abs=1e-3)
    # a real step (a displaced vehicle): accepted on the third agreeing reading
    assert depth(150, 6.5) == pytest.approx(5.05, abs=1e-3)
    assert depth(200, 6.51) == pytest.approx(5.05, abs=1e-3)
    assert depth(250, 6.52) == pytest.approx(6.52, abs=1e-3)
    assert t.rejected["depth_spike"] == 3 and t.rejected["depth_step_accepted"] == 1
    # a reading after a long gap may have moved far (the gate widens with time)
    assert depth(2250, 10.0) == pytest.approx(10.0, abs=1e-3)
    off = Telemetry(TelemetryConfig(depth_spike_m=0.0), PwmMap(), 1, 1)
    t = off
    depth(0, 5.0)
    assert depth(50, 9.0) == pytest.approx(9.0, abs=1e-3)


# ----------------------------------------------------------------------- link loss


def _commands(tap):
    return [
        (t, m.param2)
        for t, m in tap.service_messages()
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_SERVO
    ]


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_link_loss_and_return_real_time(rig, reliability) -> None:
    """Real time (a lockstep SITL integrates a link loss without waiting, so the service
    would never see time pass): the link drops for 2 s; the service goes safe within
    stale_s and controls again once telemetry is back."""
    t_on, dur = 4.0, 2.0
    events = f"  - {{time_s: {t_on}, kind: link_loss, duration_s: {dur}}}\n"
    scen = rig.scenario(HOLD + events, duration=9.0, noise=True, name="linkloss")
    truth_path = rig.tmp / "truth-linkloss.jsonl"
    sitl = rig.sitl(scen, lockstep=False, truth=truth_path)
    tap = rig.tap()
    svc = rig.service(_cfg(), port=tap.port, clock="wall")
    gaps: list[tuple[float, float]] = []
    last = None
    end = time.monotonic() + 30
    seen = 0
    while sitl.poll() is None and time.monotonic() < end:
        if tap.vehicle_datagrams != seen:
            now = time.monotonic()
            if last is not None and now - last > 0.5:
                gaps.append((last, now))
            last, seen = now, tap.vehicle_datagrams
        time.sleep(0.002)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    rows = rig.rows()
    truth = rig.truth_rows(truth_path)
    assert len(gaps) == 1, gaps
    t_lost, t_back = gaps[0]
    t0 = _commands(tap)[0][0]  # the service's tick 0 (record t_s counts from it)
    first_safe = next(r for r in rows if r["t_s"] + t0 > t_lost and r["mode"] == "failsafe")
    back = next(r for r in rows if r["t_s"] > first_safe["t_s"] and r["mode"] == "control")
    to_safe = first_safe["t_s"] + t0 - t_lost
    to_resume = back["t_s"] + t0 - t_back
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth if r["t_s"] > 2.0)
    ool = commands_out_of_limits(rows, truth)
    reliability.add(
        f"fault: link loss {dur:g}s (real time)",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=ool == 0,
        commands_out_of_limits=ool,
        note=f"safe {to_safe:.2f}s after the last datagram, control {to_resume:.2f}s after "
        f"the link returned, depth within {excursion:.2f} m",
    )
    assert "stale" in first_safe["failsafe_reason"]
    assert STALE_S - 0.06 <= to_safe <= STALE_S + 2 * PERIOD_S + 0.05, (to_safe, row_summary(rows))
    assert 0 < to_resume <= (RESUME_TICKS + 1) * PERIOD_S + 0.1, (to_resume, row_summary(rows))
    assert excursion < 0.5 and ool == 0


# --------------------------------------------------------------- restarts mid-run


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_sitl_restart_rates_requested_again_and_control_resumes(rig, reliability) -> None:
    scen = rig.scenario(HOLD, duration=8.0, noise=True, name="reboot")
    first = rig.sitl(scen, name="sitl-1", truth=rig.tmp / "truth-1.jsonl")
    svc = rig.service(_cfg())
    first.wait(40)
    time.sleep(1.5)  # the vehicle is gone for a while: the service ticks on its timeout
    second = rig.sitl(scen, name="sitl-2", truth=rig.tmp / "truth-2.jsonl")
    second.wait(40)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    again = rig.sitl_stats(second)
    rows = rig.rows()
    cut = next(i for i in range(1, len(rows)) if rows[i]["t_s"] < rows[i - 1]["t_s"] - 1.0)
    gap = [r for r in rows[:cut] if r["t_s"] > 7.9]
    second_flight = rows[cut:]
    resume = next(r for r in second_flight if r["mode"] == "control")
    after = [r for r in second_flight if r["t_s"] > resume["t_s"]]
    truth = rig.truth_rows(rig.tmp / "truth-2.jsonl")
    ool = commands_out_of_limits(rows, truth)
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth)
    reliability.add(
        "fault: SITL (vehicle) restart",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=ool == 0 and again["lockstep_timeouts"] <= 2,
        commands_out_of_limits=ool,
        note=f"rates re-requested ({again['cmd_set_message_interval']} accepted), control at "
        f"vehicle t={resume['t_s']:.2f}s of the new boot, depth within {excursion:.2f} m",
    )
    assert again["cmd_set_message_interval"] >= 3, again
    # while the vehicle was gone: the safe position (link timeout), never a control output
    lost = [r for r in gap if r["mode"] == "failsafe" and "frame" in r["failsafe_reason"]]
    assert lost and all(r["elevator_cmd_rad"] == pytest.approx(NOSE_UP_RAD) for r in lost)
    assert resume["t_s"] <= 1.0, row_summary(second_flight)
    assert after and all(r["mode"] == "control" for r in after), row_summary(second_flight)
    assert excursion < 0.3 and ool == 0


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_service_restart_control_resumes_within_40_ticks(rig, reliability) -> None:
    """Real time: the service is killed (-9, a crash) mid-run and started again, as systemd
    does. Asserted on the new process's own ticks: control within 40 ticks (2 s at 20 Hz)
    of its first tick; the wall-clock times from its link up and from the kill (start-up
    included, the machine's, not the service's) are noted in the summary."""
    scen = rig.scenario(HOLD, duration=30.0, noise=True, name="svc-restart")
    truth_path = rig.tmp / "truth-svc.jsonl"
    sitl = rig.sitl(scen, lockstep=False, truth=truth_path)
    tap = rig.tap()
    rec1, rec2 = rig.tmp / "flight-1.jsonl", rig.tmp / "flight-2.jsonl"
    svc1 = rig.service(_cfg(), port=tap.port, clock="wall", record=rec1, name="svc-1")

    def wait_cmds(n: int, after: float) -> None:
        end = time.monotonic() + 30
        while time.monotonic() < end and sum(1 for t, _ in _commands(tap) if t > after) < n:
            time.sleep(0.05)

    wait_cmds(60, 0.0)  # 3 s of control
    t_kill = time.monotonic()
    os.killpg(svc1.pid, signal.SIGKILL)
    svc1.wait(5)
    t_spawn = time.monotonic()
    n_before = len(tap.from_service)
    svc2 = rig.service(_cfg(), port=tap.port, clock="wall", record=rec2, name="svc-2")
    wait_cmds(60, t_spawn)
    assert rig.stop(svc2) == 0, svc2.output()[-3000:]
    rig.stop(sitl)
    rows2 = rig.rows(rec2)
    t_link_up = tap.from_service[n_before][0]  # the new process's first datagram
    cmds2 = [c for c in _commands(tap) if c[0] > t_spawn]
    t0 = cmds2[0][0]  # its tick 0
    first_control = next(r for r in rows2 if r["mode"] == "control")
    ticks_to_control = rows2.index(first_control)
    t_control = first_control["t_s"] + t0
    resume_s = t_control - t_link_up
    outage_s = t_control - t_kill
    truth = rig.truth_rows(truth_path)
    excursion = max(abs(r["depth_m"] - 5.0) for r in truth if r["t_s"] > 2.0)
    ool = commands_out_of_limits(rig.rows(rec1) + rows2, truth)
    reliability.add(
        "fault: service restart (kill -9)",
        inputs_tried=len(rows2),
        faults_injected=1,
        survived=ticks_to_control <= 40 and ool == 0,
        commands_out_of_limits=ool,
        note=f"control at tick {ticks_to_control}, {resume_s:.2f}s after the new process's "
        f"link was up ({outage_s:.2f}s after the kill, start-up included), "
        f"depth within {excursion:.2f} m",
    )
    assert ticks_to_control <= 40, (ticks_to_control, resume_s, row_summary(rows2))
    assert all(r["mode"] == "control" for r in rows2 if r["t_s"] > first_control["t_s"])
    assert excursion < 0.5 and ool == 0
