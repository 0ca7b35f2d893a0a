"""The stern-plane authority monitor and its action over MAVLink: ``autopilot run`` against
``auv-sitl --lockstep``, two processes on loopback UDP.

What is on the wire is read from the service's tlog (both directions: its STATUSTEXT,
NAMED_VALUE_FLOAT and DO_SET_MODE, the vehicle's HEARTBEAT and COMMAND_ACK); what the
vehicle did from the SITL's ground-truth record. Figures in docs/service.md ("Loss of
stern-plane authority").
"""

from __future__ import annotations

import itertools
import math
import os
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from auv_common.record import read

pytestmark = pytest.mark.e2e

FAULT_S = 15.0  # the fault and a new depth target, together
SERVICE = {"target_depth_m": 5.0, "telemetry": {"speed_source": "vfr_hud"}}


def _scenario(
    tmp: Path, name: str, duration_s: float, depth_m: float, speed: float, events: list
) -> Path:
    """A noisy scenario file starting level at ``depth_m`` and ``speed``."""
    body = {
        "name": name,
        "duration_s": duration_s,
        "noise": True,
        "initial": {"depth_m": depth_m, "pitch_deg": 0.0, "speed_mps": speed},
        "events": events,
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def _fault_scenario(
    tmp: Path, kind: str, speed: float, duration_s: float = 22.0, hold_m: float = 5.0
) -> Path:
    """Hold 5 m; at 15 s the fault and a dive 5 m deeper (as tests/control/test_authority.py)."""
    events = [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": hold_m},
        {"time_s": FAULT_S, "kind": kind},
        {"time_s": FAULT_S, "kind": "depth_target", "depth_m": hold_m + 5.0},
    ]
    return _scenario(tmp, f"{kind}-{speed:g}", duration_s, hold_m, speed, events)


def _fly(loop: Any, tools: Any, scenario: Path, config: dict[str, Any]) -> dict[str, Any]:
    """One lockstep flight; the service's record, its tlog messages, the SITL's truth."""
    truth = loop.tmp / f"{scenario.stem}-truth.jsonl"
    tlog = loop.tmp / f"{scenario.stem}.tlog"
    if loop.record.exists():
        loop.record.unlink()  # one record per flight
    cfg = {**SERVICE, **config, "record": {"tlog": str(tlog)}, "gcs": {"status_hz": 50.0}}
    sitl = loop.sitl(scenario, truth=truth)
    svc = loop.service(config=cfg)
    sitl.wait(90)
    time.sleep(0.3)  # a few status-task turns publish the last verdict (NAMED_VALUE_FLOAT)
    svc.signal(15)
    assert svc.wait(10) == 0, svc.output()[-3000:]
    msgs = []
    mlog = mavutil.mavlink_connection(str(tlog))
    while (m := mlog.recv_match()) is not None:
        msgs.append(m)
    return {
        "rows": loop.rows(),
        "msgs": msgs,
        "truth": read(truth),
        "sitl": tools.sitl_stats(sitl),
        "log": svc.output(),
    }


def _texts(msgs: list[Any], prefix: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == "STATUSTEXT" and m.text.startswith(prefix)]


def _first_lost_s(rows: list[dict[str, Any]]) -> float | None:
    return next((r["t_s"] for r in rows if r["authority_health"] == 2), None)


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("kind", ["fin_stuck", "fin_disconnected"])
def test_a_dead_fin_is_found_over_mavlink_at_three_speeds(loop: Any, tools: Any, kind: str) -> None:
    """One lockstep flight per speed: ``lost`` never before the fault; within 3 s of the
    fault and the dive at 1.5 and 2.0 m/s, within 5 s at 1.25 m/s (0.69x the fin authority:
    the window needs more fin motion); at 1.0 m/s the monitor mostly does not decide
    (docs/authority.md), so that figure is reported, only never early."""
    found: dict[float, float | None] = {}
    for speed in (1.0, 1.25, 1.5, 2.0):
        run = _fly(loop, tools, _fault_scenario(loop.tmp, kind, speed), {})
        rows = run["rows"]
        t = _first_lost_s(rows)
        found[speed] = None if t is None else round(t - FAULT_S, 2)
        assert t is None or t >= FAULT_S, (speed, t)  # never a false alarm before the fault
        lost = _texts(run["msgs"], "Authority lost")
        if t is None:
            assert not lost
            continue
        # announced once, CRITICAL, with the reason; published; the elevator held safe
        assert len(lost) == 1 and lost[0].severity == mavutil.mavlink.MAV_SEVERITY_CRITICAL
        assert "no pitch response" in "".join(
            m.text for m in run["msgs"] if m.get_type() == "STATUSTEXT"
        )
        auth = [m.value for m in run["msgs"] if m.get_type() == "NAMED_VALUE_FLOAT"]
        assert 2.0 in [
            m.value for m in run["msgs"] if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "auth"
        ], auth[-20:]
        after = [r for r in rows if r["t_s"] > t]
        assert after and all(r["mode"] == "authority_lost" for r in after if r["mode"] != "off")
        assert all(r["elevator_cmd_rad"] == 0.0 for r in after)  # safe_mode trim
        assert run["sitl"]["cmd_set_mode"] == 0  # action alert: no mode change
    print(f"\n{kind} over MAVLink: detection after the fault and dive (s): {found}")
    for speed in (1.5, 2.0):
        assert found[speed] is not None and found[speed] <= 3.0, found
    assert found[1.25] is not None and found[1.25] <= 5.0, found


def _speed_change(tmp: Path) -> Path:
    events = [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": 8.0},
        {"time_s": 15.0, "kind": "set_speed", "speed_mps": 1.0},
        {"time_s": 25.0, "kind": "depth_target", "depth_m": 4.0},
        {"time_s": 40.0, "kind": "set_speed", "speed_mps": 2.0},
        {"time_s": 45.0, "kind": "depth_target", "depth_m": 9.0},
    ]
    return _scenario(tmp, "speed-change-short", 60.0, 5.0, 1.5, events)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_no_alarm_on_the_nominal_scenarios_over_mavlink(loop: Any, tools: Any) -> None:
    """paper, hold, the shipped speed-change (10 m changes while the surge goes 1.5 -> 1.0
    -> 2.0 m/s) and a second speed change (1.5 -> 1.0 -> 2.0 m/s, 4-5 m changes), asmc: the
    health stays ok in every row, no Authority STATUSTEXT, NAMED_VALUE_FLOAT auth 0."""
    for scenario in (
        tools.scenarios / "paper.yaml",
        tools.scenarios / "hold.yaml",
        tools.scenarios / "speed-change.yaml",
        _speed_change(loop.tmp),
    ):
        run = _fly(loop, tools, scenario, {"target_depth_m": None})
        rows = [r for r in run["rows"] if r["mode"] == "control"]
        assert len(rows) > 0.9 * len(run["rows"]), scenario.name
        assert {r["authority_health"] for r in run["rows"]} == {0}, scenario.name
        eff = [r["authority_effectiveness"] for r in rows]
        assert any(math.isfinite(e) for e in eff)  # the monitor ran and was published
        assert not _texts(run["msgs"], "Authority"), scenario.name
        auth = {m.value for m in run["msgs"] if m.get_type() == "NAMED_VALUE_FLOAT"
                and m.name == "auth"}  # fmt: skip
        assert auth == {0.0}, (scenario.name, auth)
        print(f"\n{scenario.stem}: {len(run['rows'])} ticks, health ok in all, auth {auth}")


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_surface_action_puts_the_vehicle_in_surface_mode_and_it_rises(
    loop: Any, tools: Any
) -> None:
    """``authority.action: surface``, a fin stuck at the start of a dive at 1.5 m/s: the
    service sends DO_SET_MODE 9 once, the vehicle HEARTBEAT reports custom mode 9, the
    outcome is logged and sent; the SITL truth shows the vehicle rising."""
    scen = _fault_scenario(loop.tmp, "fin_stuck", 1.5, duration_s=40.0, hold_m=20.0)
    run = _fly(loop, tools, scen, {"target_depth_m": 20.0, "authority": {"action": "surface"}})
    t_lost = _first_lost_s(run["rows"])
    assert t_lost is not None and t_lost - FAULT_S <= 3.0
    sent = [
        m
        for m in run["msgs"]
        if m.get_type() == "COMMAND_LONG" and m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE
    ]
    assert len(sent) == 1  # confirmed at the first try
    assert sent[0].param1 == mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert sent[0].param2 == 9.0
    acks = [
        m
        for m in run["msgs"]
        if m.get_type() == "COMMAND_ACK" and m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE
    ]
    assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_ACCEPTED]
    modes = [m.custom_mode for m in run["msgs"] if m.get_type() == "HEARTBEAT" and
             m.get_srcSystem() == 1 and m.get_srcComponent() == 1]  # fmt: skip
    assert modes[0] == 19 and modes[-1] == 9
    confirmed = _texts(run["msgs"], "SURFACE mode confirmed")
    assert len(confirmed) == 1, [m.text for m in run["msgs"] if m.get_type() == "STATUSTEXT"]
    assert "surface mode confirmed" in run["log"]
    took_s = float(confirmed[0].text.split("confirmed ")[1].split("s after")[0])
    assert 0.0 < took_s <= 2.0, confirmed[0].text
    assert run["sitl"]["cmd_set_mode"] == 1 and run["sitl"]["fin_ignored_surface"] > 0
    # the vehicle rises: truth depth over the last 10 s of the run
    truth = run["truth"]
    t_end = truth[-1]["t_s"]
    z0 = next(r["depth_m"] for r in truth if r["t_s"] >= t_end - 10.0)
    z1 = truth[-1]["depth_m"]
    rate = (z1 - z0) / 10.0
    peak = max(r["depth_m"] for r in truth)
    print(
        f"\nsurface: lost {t_lost - FAULT_S:.2f} s after the fault, mode confirmed {took_s:.2f} s "
        f"after the request, deepest {peak:.2f} m, last 10 s {rate:+.3f} m/s, end {z1:.2f} m"
    )
    assert rate < -0.3
    assert 0.0 < z1 < peak - 5.0  # (the plant has no free surface: the run ends below it)


@pytest.mark.slow
@pytest.mark.timeout(180)
@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_a_plane_at_30_percent_stays_in_control_over_mavlink(
    loop: Any, tools: Any, name: str
) -> None:
    """Relaxed spec for ``fin_gain 0.3`` from 5 s and a 5 -> 10 m step at 30 s, 1.5 m/s
    (as tests/control/test_authority.py): never ``lost``; ``degraded`` before the step,
    announced once as NOTICE (information, not an alarm) and in force at the end; the law
    plans with the weak fin (record ``law_scale`` and NAMED_VALUE_FLOAT ``law_scale`` at
    0.1-0.35 after the step: asmc's identified B1, smc's nominal B1 times the monitor's
    scale); truth overshoot <= 0.2 m; within +-0.2 m of 10 m by 20 s after the step; RMS
    error over the last 10 s <= 0.05 m."""
    step_s = 30.0
    events = [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 5.0, "kind": "fin_gain", "factor": 0.3},
        {"time_s": step_s, "kind": "depth_target", "depth_m": 10.0},
    ]
    scen = _scenario(loop.tmp, f"fin-gain-{name}", 70.0, 5.0, 1.5, events)
    run = _fly(loop, tools, scen, {"control": {"controller": name}})
    rows = run["rows"]
    assert {r["controller"] for r in rows if r["mode"] == "control"} == {name}
    health = [r["authority_health"] for r in rows]
    assert 2 not in health
    t_degraded = next((r["t_s"] for r in rows if r["authority_health"] == 1), None)
    truth = [r for r in run["truth"] if r["t_s"] >= step_s]
    z = [r["depth_m"] for r in truth]
    overshoot = max(z) - 10.0
    outside = [r["t_s"] for r in truth if abs(r["depth_m"] - 10.0) > 0.2]
    settled = (outside[-1] if outside else step_s) - step_s
    tail = [r["depth_m"] - 10.0 for r in truth if r["t_s"] >= step_s + 30.0]
    rms = math.sqrt(sum(e * e for e in tail) / len(tail))
    scales = sorted(r["law_scale"] for r in rows if r["t_s"] >= step_s and r["mode"] == "control")
    scale = scales[len(scales) // 2]
    published = [m.value for m in run["msgs"]
                 if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "law_scale"]  # fmt: skip
    texts = _texts(run["msgs"], "Authority degraded")
    print(
        f"\nfin_gain 0.3 over MAVLink, {name}: degraded from {t_degraded} s, overshoot "
        f"{overshoot:.3f} m, within +-0.2 m {settled:.2f} s after the step, RMS (last 10 s) "
        f"{rms:.4f} m, law scale (median after the step) {scale:.3f}, last published "
        f"{published[-1]:.3f}, degraded texts {len(texts)}"
    )
    assert t_degraded is not None and t_degraded < step_s
    assert health[-1] == 1
    assert 0.1 <= scale <= 0.35 and 0.1 <= published[-1] <= 0.35
    assert overshoot <= 0.2
    assert settled <= 20.0
    assert rms <= 0.05
    # each change announced once, as information: as many NOTICEs as entries into degraded
    entries = sum(1 for a, b in itertools.pairwise(health) if b == 1 and a != 1)
    assert entries == 1 and len(texts) == entries
    assert all(m.severity == mavutil.mavlink.MAV_SEVERITY_NOTICE for m in texts)


HOLD_JAM_S = 14.3  # 0.3 s after a 0.5 m nudge, while the fin corrects it


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_fin_jammed_where_it_stands_during_a_hold_is_lost_over_mavlink_either_side(
    loop: Any, tools: Any
) -> None:
    """Holding 5 m at 1.25, 1.5 and 2.0 m/s, the vehicle nudged 0.5 m down (the fin then
    stands nose-up) or up (nose-down) at 14 s and the plane jammed where it stands 0.3 s
    later: ``lost`` never before the jam and within 3 s of it, announced once (CRITICAL,
    the stop rule's reason), every tick after it ``authority_lost`` with the elevator at
    trim and the reason in the record (or failsafe, pitch envelope, once the jammed plane
    has pitched the vehicle beyond it)."""
    found: dict[tuple[float, float], float | None] = {}
    for speed in (1.25, 1.5, 2.0):
        for nudge in (0.5, -0.5):
            events = [
                {"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
                {"time_s": 14.0, "kind": "displace_depth", "delta_m": nudge},
                {"time_s": HOLD_JAM_S, "kind": "fin_stuck"},
            ]
            name = f"hold-jam-{speed:g}-{'down' if nudge > 0 else 'up'}"
            run = _fly(loop, tools, _scenario(loop.tmp, name, 22.0, 5.0, speed, events), {})
            rows = run["rows"]
            jam = next(r for r in rows if r["t_s"] >= HOLD_JAM_S - 0.05 - 1e-6)
            assert (jam["elevator_cmd_rad"] < 0.0) == (nudge > 0.0), jam  # the side chosen
            t = _first_lost_s(rows)
            found[speed, nudge] = None if t is None else round(t - HOLD_JAM_S, 2)
            assert t is not None and t >= HOLD_JAM_S, (speed, nudge, t)
            lost = _texts(run["msgs"], "Authority lost")
            assert len(lost) == 1 and lost[0].severity == mavutil.mavlink.MAV_SEVERITY_CRITICAL
            # after it: authority_lost, or failsafe once the jammed plane has pitched the
            # vehicle beyond the pitch envelope; the elevator at trim either way
            after = [r for r in rows if r["t_s"] > t]
            assert after and {r["mode"] for r in after} <= {"authority_lost", "failsafe"}
            assert all(r["elevator_cmd_rad"] == 0.0 for r in after)
            assert all(r["failsafe_reason"].startswith("fin at its stop") for r in after
                       if r["mode"] == "authority_lost")  # fmt: skip
            assert all("pitch" in r["failsafe_reason"] for r in after if r["mode"] == "failsafe")
    print(f"\nhold jam over MAVLink: detection after the jam (s) {found}")
    assert all(v is not None and v <= 3.0 for v in found.values()), found


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_fin_disconnected_from_the_start_at_a_shallow_hold_is_lost_over_mavlink(
    loop: Any, tools: Any
) -> None:
    """Holding 2 m with the plane disconnected from the start (it streamlines at trim
    while the servo echoes every command): the law goes to its stop and the vehicle does
    not answer; ``lost`` within 5 s of the start, the elevator then at trim."""
    events = [{"time_s": 0.0, "kind": "depth_target", "depth_m": 2.0},
              {"time_s": 0.0, "kind": "fin_disconnected"}]  # fmt: skip
    run = _fly(loop, tools, _scenario(loop.tmp, "shallow-loose", 20.0, 2.0, 1.5, events),
               {"target_depth_m": 2.0})  # fmt: skip
    rows = run["rows"]
    t = _first_lost_s(rows)
    print(f"\ndisconnected from the start at 2 m over MAVLink: lost at {t} s")
    assert t is not None and t <= 5.0, [(r["t_s"], r["mode"]) for r in rows[::20]]
    assert all(r["elevator_cmd_rad"] == 0.0 for r in rows if r["t_s"] > t)
    assert len(_texts(run["msgs"], "Authority lost")) == 1


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_at_0_m_s_the_service_says_no_fin_authority_and_holds_the_elevator_at_trim(
    loop: Any, tools: Any
) -> None:
    """A SITL at 0 m/s (speed from VFR_HUD), ``authority.action: surface``: from the first
    controlled tick the record says authority_health 3 (no authority) and mode
    ``authority_lost`` with the reason, the elevator at trim instead of at its stop, one
    WARNING STATUSTEXT; it is not a loss of the plane, so no SURFACE mode is asked for."""
    events = [{"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0}]
    run = _fly(loop, tools, _scenario(loop.tmp, "still", 40.0, 5.0, 0.0, events),
               {"authority": {"action": "surface"}})  # fmt: skip
    rows = [r for r in run["rows"] if r["mode"] != "failsafe"]
    assert len(rows) > 0.9 * len(run["rows"])
    assert {r["authority_health"] for r in rows} == {3}, {r["authority_health"] for r in rows}
    assert {r["mode"] for r in rows} == {"authority_lost"}
    assert all(r["elevator_cmd_rad"] == 0.0 for r in rows)
    assert all("holds" in r["failsafe_reason"] and "deg of pitch" in r["failsafe_reason"]
               for r in rows)  # fmt: skip
    texts = _texts(run["msgs"], "No fin authority")
    assert len(texts) == 1 and texts[0].severity == mavutil.mavlink.MAV_SEVERITY_WARNING
    assert not _texts(run["msgs"], "Authority lost")
    assert run["sitl"]["cmd_set_mode"] == 0
