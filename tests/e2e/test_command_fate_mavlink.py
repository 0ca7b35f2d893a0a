"""Commands that do not take effect, over MAVLink: ``autopilot run`` against ``auv-sitl
--lockstep`` on loopback UDP, the SITL attacked the way a real flight controller fails.

What the service said is read from its flight record (mode, reason, command fate per tick)
and its tlog (STATUSTEXT, NAMED_VALUE_FLOAT, the vehicle's COMMAND_ACK and STATUSTEXT).
Figures in docs/service.md ("Command fate and no_actuation").
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

MAV = mavutil.mavlink
FRAME_S = 0.05  # the lockstep frame and tick period (20 Hz)


def _scenario(tmp: Path, name: str, duration_s: float, events: list[dict[str, Any]]) -> Path:
    body = {
        "name": name,
        "duration_s": duration_s,
        "noise": True,
        "initial": {"depth_m": 5.0, "pitch_deg": 0.0, "speed_mps": 1.5},
        "events": [{"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0}, *events],
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def tlog_messages(tlog: Path) -> list[Any]:
    """Every message of a tlog (both directions)."""
    out = []
    mlog = mavutil.mavlink_connection(str(tlog))
    while (m := mlog.recv_match()) is not None:
        out.append(m)
    return out


def statustexts(msgs: list[Any], src_component: int = 191) -> list[tuple[int, str]]:
    """(severity, text) of the STATUSTEXTs one component sent (191: the service), the
    chunks of a long one (MAVLink 2 ``id``, ``chunk_seq``) joined."""
    out: list[tuple[int, str]] = []
    open_ids: dict[int, int] = {}  # STATUSTEXT id -> its index in out
    for m in msgs:
        if m.get_type() != "STATUSTEXT" or m.get_srcComponent() != src_component:
            continue
        sid = getattr(m, "id", 0)
        if sid and sid in open_ids and getattr(m, "chunk_seq", 0) > 0:
            i = open_ids[sid]
            out[i] = (out[i][0], out[i][1] + m.text)
            continue
        if sid:
            open_ids[sid] = len(out)
        out.append((m.severity, m.text))
    return out


def _window(rows: list[dict[str, Any]], t0: float, t1: float) -> list[dict[str, Any]]:
    return [r for r in rows if t0 <= r["t_s"] < t1]


@pytest.mark.timeout(180)
def test_a_flight_controller_that_starts_refusing_do_set_servo_is_no_actuation_at_once(
    loop: Any, tools: Any
) -> None:
    """A ground station sets SERVO9_FUNCTION to a motor at 8 s (the SITL then answers each
    DO_SET_SERVO 9 with MAV_RESULT_FAILED and "Channel 9 is already in use", as ArduSub)
    and back to disabled at 16 s. Every tick from the first refusal's ACK (one frame later)
    to the first accepted one is ``no_actuation`` with the reason; one WARNING, one
    CRITICAL after 3 s, the authority action's ``lost``, and the way back announced."""
    refuse_s, restore_s = 8.0, 16.0
    events = [
        {"time_s": refuse_s, "kind": "servo_function", "servo": 9, "function": 33},
        {"time_s": restore_s, "kind": "servo_function", "servo": 9, "function": 0},
    ]
    scen = _scenario(loop.tmp, "refused", 24.0, events)
    tlog = loop.tmp / "refused.tlog"
    sitl = loop.sitl(scen)
    cfg = {"target_depth_m": 5.0, "record": {"tlog": str(tlog)}, "gcs": {"status_hz": 20.0}}
    svc = loop.service(config=cfg)
    assert tools.finish(sitl, svc, 120) == 0, svc.output()[-3000:]
    rows = loop.rows()
    msgs = tlog_messages(tlog)
    stats = tools.sitl_stats(sitl)
    assert stats["cmd_set_servo_refused"] > 100, stats
    # the vehicle's own words, as ArduSub says them
    fc_texts = [t for _, t in statustexts(msgs, src_component=1)]
    assert "ServoRelayEvent: Channel 9 is already in use" in fc_texts
    before = _window(rows, 2.0, refuse_s)
    assert before and {r["mode"] for r in before} == {"control"}, {r["mode"] for r in before}
    assert {r["command_fate"] for r in before} == {"accepted"}
    # the first refused command is the one of the tick at refuse_s; its ACK comes with the
    # next frame: from that tick on, no_actuation until the first accepted ACK (the same
    # one frame after restore_s)
    refused = _window(rows, refuse_s + FRAME_S - 1e-6, restore_s + FRAME_S - 1e-6)
    assert refused and all(r["mode"] == "no_actuation" for r in refused), [
        (r["t_s"], r["mode"]) for r in refused if r["mode"] != "no_actuation"
    ]
    assert all(r["command_fate"] == "refused" for r in refused)
    assert all(r["failsafe_reason"] == "command refused by the vehicle (failed)" for r in refused)
    assert all(r["elevator_cmd_rad"] == 0.0 for r in refused)  # the safe position (trim)
    first_bad = next(r["t_s"] for r in rows if r["mode"] == "no_actuation")
    detection_s = first_bad - refuse_s
    # after critical_s (3 s) the stern plane counts as lost: the authority action's verdict
    escalated = [r for r in refused if r["authority_health"] == 2]
    assert escalated and escalated[0]["t_s"] - first_bad == pytest.approx(3.0, abs=FRAME_S)
    after = _window(rows, restore_s + FRAME_S - 1e-6, 30.0)
    assert after and {r["mode"] for r in after} == {"control"}, {r["mode"] for r in after}
    assert {r["authority_health"] for r in after} == {0}
    texts = statustexts(msgs)
    ours = [(s, t) for s, t in texts if t.startswith(("No actuation", "Actuation back"))]
    assert ours == [
        (MAV.MAV_SEVERITY_WARNING, "No actuation: command refused by the vehicle (failed)"),
        (MAV.MAV_SEVERITY_CRITICAL,
         "No actuation for 3.0s: command refused by the vehicle (failed)"),
        (MAV.MAV_SEVERITY_NOTICE, ours[2][1]),
    ], ours  # fmt: skip
    assert ours[2][1].startswith("Actuation back: commands accepted (none for 8.")
    lost = [(s, t) for s, t in texts if t.startswith("Authority lost")]
    assert lost == [(MAV.MAV_SEVERITY_CRITICAL,
                     "Authority lost: no actuation (command refused by the vehicle (failed)); "
                     "elevator safe")], texts  # fmt: skip
    # every change of no_act is published, in order (the tick it changes)
    published = [m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"
                 and m.name == "no_act"]  # fmt: skip
    changes = [v for k, v in enumerate(published) if k == 0 or v != published[k - 1]]
    assert changes == [0.0, 1.0, 2.0, 0.0], changes
    back_s = after[0]["t_s"]
    print(f"\nrefused from {refuse_s} s: no_actuation from {first_bad:.2f} s "
          f"(+{detection_s:.2f} s), {len(refused)} ticks, back at {back_s:.2f} s")  # fmt: skip
    assert detection_s == pytest.approx(FRAME_S)


@pytest.mark.timeout(120)
def test_the_heartbeat_says_critical_then_emergency_while_commands_are_refused(
    loop: Any, tools: Any
) -> None:
    """Real time (the heartbeat runs on the wall clock at 1 Hz): the vehicle refuses every
    DO_SET_SERVO from 3 s on. The service's HEARTBEAT ``system_status`` goes ACTIVE ->
    CRITICAL (no_actuation) -> EMERGENCY (past critical_s)."""
    refuse = {"time_s": 3.0, "kind": "servo_function", "servo": 9, "function": 33}
    scen = _scenario(loop.tmp, "refused-rt", 12.0, [refuse])
    tlog = loop.tmp / "refused-rt.tlog"
    sitl = loop.sitl(scen, lockstep=False)
    svc = loop.service(config={"target_depth_m": 5.0, "record": {"tlog": str(tlog)},
                               "tick_hz": 20.0}, clock="wall")  # fmt: skip
    sitl.wait(60)
    time.sleep(0.2)
    assert tools.finish(sitl, svc, 5) == 0, svc.output()[-3000:]
    msgs = tlog_messages(tlog)
    states = [m.system_status for m in msgs if m.get_type() == "HEARTBEAT"
              and m.get_srcComponent() == 191]  # fmt: skip
    seen = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    active, critical, emergency = (
        MAV.MAV_STATE_ACTIVE,
        MAV.MAV_STATE_CRITICAL,
        MAV.MAV_STATE_EMERGENCY,
    )
    assert active in seen and critical in seen and emergency in seen, seen
    assert seen.index(active) < seen.index(critical) < seen.index(emergency), seen
    rows = loop.rows()
    tail = [r for r in rows if r["mode"] != "failsafe"][-20:]
    assert {r["mode"] for r in tail} == {"no_actuation"}


@pytest.mark.timeout(180)
def test_rc_override_the_vehicle_ignores_from_the_start_is_contradicted_by_the_servo_echo(
    loop: Any, tools: Any
) -> None:
    """Real time. RC override sent as a system id the vehicle does not take as its GCS
    (SYSID_MYGCS 255, the service configured 254): the vehicle ignores every override from
    the first, and RC override has no ACK, so the servo echo is the only evidence. It flows
    but reads servo9 0 (not driven, as ArduSub's until the output is first driven):
    ``contradicted`` ``echo_latency_s`` + ``echo_contradict_s`` (0.8 s) after the commands
    start, every tick after it ``no_actuation`` (the law flies on, unbelieved); one WARNING,
    one CRITICAL."""
    scen = _scenario(loop.tmp, "rc-ignored", 8.0, [])
    tlog = loop.tmp / "rc.tlog"
    sitl = loop.sitl(scen, lockstep=False)  # (an ignored override would hold every frame)
    cfg = {"target_depth_m": 5.0, "record": {"tlog": str(tlog)},
           "output": {"form": "rc_override", "gcs_sysid": 254}}  # fmt: skip
    svc = loop.service(config=cfg, clock="wall")
    assert tools.finish(sitl, svc, 120) == 0, svc.output()[-3000:]
    stats = tools.sitl_stats(sitl)
    assert stats["rc_override_foreign"] > 100 and stats["cmd_rc_override"] == 0, stats
    rows = loop.rows()
    first = next((r for r in rows if r["mode"] == "no_actuation"), None)
    assert first is not None, {(r["mode"], r["command_fate"]) for r in rows}
    assert first["command_fate"] == "contradicted"
    assert first["failsafe_reason"].startswith(
        "servo echo servo9 reads 0 (not driven), commanded "
    ), first["failsafe_reason"]
    # before it nothing confirmed the commands (never echoed) for less than the hold
    before = [r for r in rows if r["t_s"] < first["t_s"]]
    assert {r["command_fate"] for r in before} == {"unconfirmed"}, before
    detection_s = first["t_s"] - rows[0]["t_s"]  # from the first tick (its command)
    assert detection_s >= 0.8  # the hold: the vehicle's first ticks are no evidence
    # no flapping: every tick after it no_actuation while the override stays ignored
    after = [r for r in rows if r["t_s"] >= first["t_s"] and r["mode"] != "failsafe"]
    assert {r["mode"] for r in after} == {"no_actuation"}, {r["mode"] for r in after}
    assert {r["command_fate"] for r in after} == {"contradicted"}
    texts = [(s, t) for s, t in statustexts(tlog_messages(tlog))
             if t.startswith(("No actuation", "Actuation back"))]  # fmt: skip
    assert [s for s, _ in texts] == [MAV.MAV_SEVERITY_WARNING, MAV.MAV_SEVERITY_CRITICAL], texts
    assert texts[0][1].startswith("No actuation: servo echo servo9 reads 0 (not driven)")
    print(f"\nRC override ignored from the start: no_actuation {detection_s:.2f} s after the "
          f"first command, {sum(r['mode'] == 'no_actuation' for r in rows)} of {len(rows)} "
          "ticks")  # fmt: skip


@pytest.mark.timeout(180)
def test_do_set_actuator_refused_by_the_vehicle_is_no_actuation_until_it_is_accepted_again(
    loop: Any, tools: Any
) -> None:
    """Output form ``actuator``: a ground station assigns the elevator's output to a motor
    at 4 s (the SITL then answers each DO_SET_ACTUATOR with MAV_RESULT_FAILED, as ArduSub
    when no output carries the actuator function) and disables it again at 8 s. Every tick
    from the first refusal's ACK (one frame later) to the first accepted one is
    ``no_actuation`` with the reason; one WARNING, one CRITICAL after 3 s, the way back."""
    refuse_s, restore_s = 4.0, 8.0
    events = [
        {"time_s": refuse_s, "kind": "servo_function", "servo": 9, "function": 33},
        {"time_s": restore_s, "kind": "servo_function", "servo": 9, "function": 0},
    ]
    scen = _scenario(loop.tmp, "actuator-refused", 12.0, events)
    tlog = loop.tmp / "actuator.tlog"
    sitl = loop.sitl(scen)
    cfg = {"target_depth_m": 5.0, "record": {"tlog": str(tlog)}, "output": {"form": "actuator"}}
    svc = loop.service(config=cfg)
    assert tools.finish(sitl, svc, 120) == 0, svc.output()[-3000:]
    rows = loop.rows()
    stats = tools.sitl_stats(sitl)
    assert stats["cmd_set_actuator_refused"] == round((restore_s - refuse_s) / FRAME_S), stats
    before = _window(rows, 2.0, refuse_s)
    assert before and {(r["mode"], r["command_fate"]) for r in before} == {("control", "accepted")}
    refused = _window(rows, refuse_s + FRAME_S - 1e-6, restore_s + FRAME_S - 1e-6)
    assert len(refused) == round((restore_s - refuse_s) / FRAME_S), len(refused)
    assert {(r["mode"], r["command_fate"], r["failsafe_reason"]) for r in refused} == {
        ("no_actuation", "refused", "command refused by the vehicle (failed)")}  # fmt: skip
    assert all(r["elevator_cmd_rad"] == 0.0 for r in refused)  # the safe position (trim)
    after = _window(rows, restore_s + FRAME_S - 1e-6, 30.0)
    assert after and {(r["mode"], r["command_fate"]) for r in after} == {("control", "accepted")}
    first_bad = next(r["t_s"] for r in rows if r["mode"] == "no_actuation")
    texts = [(s, t) for s, t in statustexts(tlog_messages(tlog))
             if t.startswith(("No actuation", "Actuation back"))]  # fmt: skip
    assert texts == [
        (MAV.MAV_SEVERITY_WARNING, "No actuation: command refused by the vehicle (failed)"),
        (MAV.MAV_SEVERITY_CRITICAL,
         "No actuation for 3.0s: command refused by the vehicle (failed)"),
        (MAV.MAV_SEVERITY_NOTICE, "Actuation back: commands accepted (none for 4.0s)"),
    ], texts  # fmt: skip
    print(
        f"\nDO_SET_ACTUATOR refused from {refuse_s} s: no_actuation from {first_bad:.2f} s "
        f"(+{first_bad - refuse_s:.2f} s), {len(refused)} ticks, back at {after[0]['t_s']:.2f} s"
    )
    assert first_bad - refuse_s == pytest.approx(FRAME_S)


@pytest.mark.timeout(180)
def test_a_flight_controller_on_tcp_that_stops_reading_is_no_actuation_within_a_second(
    loop: Any, tools: Any
) -> None:
    """The service connected over TCP (``--connect tcp:...``, as to ArduSub's SERIAL1), the
    SITL serving ``tcpin:``; it stops reading for 5 s from 6 s on (``read_stall``) while its
    telemetry keeps flowing, in lockstep at 20 Hz: the DO_SET_SERVO ACKs stop, and after
    ``actuation.ack_timeout_ticks`` (10 ticks, 0.5 s) every tick is ``no_actuation``
    (unanswered) until the SITL reads its backlog and answers; one WARNING, one CRITICAL
    after 3 s, back to control announced."""
    from auv_lab.processes import LOOPBACK, free_tcp_port

    stall_s, length_s = 6.0, 5.0
    port = free_tcp_port()
    stall = {"time_s": stall_s, "kind": "read_stall", "duration_s": length_s}
    scen = _scenario(loop.tmp, "tcp-stall", 16.0, [stall])
    tlog = loop.tmp / "tcp.tlog"
    sitl = loop.sitl(scen, "--listen", f"tcpin:{LOOPBACK}:{port}")  # (the last --listen wins)
    svc = loop.service(config={"target_depth_m": 5.0, "record": {"tlog": str(tlog)}},
                       connect=f"tcp:{LOOPBACK}:{port}")  # fmt: skip
    assert tools.finish(sitl, svc, 120) == 0, svc.output()[-3000:]
    stats = tools.sitl_stats(sitl)
    assert stats["frames_read_stalled"] == round(length_s / FRAME_S), stats
    rows = loop.rows()
    before = _window(rows, 2.0, stall_s)
    assert before and {(r["mode"], r["command_fate"]) for r in before} == {("control", "accepted")}
    first = next(r["t_s"] for r in rows if r["mode"] == "no_actuation")
    detection_s = first - stall_s
    stalled = _window(rows, first, stall_s + length_s)
    assert stalled and {(r["mode"], r["command_fate"]) for r in stalled} == {
        ("no_actuation", "unanswered")}  # fmt: skip
    assert all(r["failsafe_reason"].startswith("no COMMAND_ACK for") for r in stalled)
    after = _window(rows, stall_s + length_s + 2 * FRAME_S, 30.0)
    assert after and {r["mode"] for r in after} == {"control"}, {r["mode"] for r in after}
    texts = [(s, t) for s, t in statustexts(tlog_messages(tlog))
             if t.startswith(("No actuation", "Actuation back"))]  # fmt: skip
    assert [s for s, _ in texts] == [MAV.MAV_SEVERITY_WARNING, MAV.MAV_SEVERITY_CRITICAL,
                                     MAV.MAV_SEVERITY_NOTICE], texts  # fmt: skip
    assert texts[0][1] == "No actuation: no COMMAND_ACK for 10 commands"
    print(f"\nread stall {stall_s}-{stall_s + length_s} s over TCP: no_actuation from "
          f"{first:.2f} s (+{detection_s:.2f} s), {len(stalled)} ticks")  # fmt: skip
    # the command of the tick at stall_s is the first one left unread: ten ticks later
    assert detection_s == pytest.approx(10 * FRAME_S, abs=1e-6)


@pytest.mark.timeout(120)
def test_rc_override_with_no_servo_echo_is_control_unconfirmed_and_said_so(
    loop: Any, tools: Any
) -> None:
    """RC override obeyed, but the service reads no servo echo (``telemetry.feedback_servo``
    0): nothing confirms or contradicts the commands, so every tick flies (``control``) with
    the fate ``unconfirmed``, and after ``critical_s`` (3 s) one NOTICE says so."""
    scen = _scenario(loop.tmp, "rc-no-echo", 8.0, [])
    tlog = loop.tmp / "rc-no-echo.tlog"
    sitl = loop.sitl(scen)
    cfg = {"target_depth_m": 5.0, "record": {"tlog": str(tlog)},
           "output": {"form": "rc_override"}, "telemetry": {"feedback_servo": 0}}  # fmt: skip
    svc = loop.service(config=cfg)
    assert tools.finish(sitl, svc, 120) == 0, svc.output()[-3000:]
    assert tools.sitl_stats(sitl)["cmd_rc_override"] > 100
    rows = [r for r in loop.rows() if r["t_s"] >= 1.0]
    assert rows and {(r["mode"], r["command_fate"]) for r in rows} == {("control", "unconfirmed")}
    texts = [(s, t) for s, t in statustexts(tlog_messages(tlog))
             if t.startswith(("Commands unconfirmed", "No actuation"))]  # fmt: skip
    assert texts == [(MAV.MAV_SEVERITY_NOTICE, "Commands unconfirmed: no fresh servo echo "
                      "(SERVO_OUTPUT_RAW): nothing confirms")], texts  # fmt: skip
