"""auv-sitl --lockstep over real UDP: frames, waits, the three elevator forms, bad input.

Each test starts the installed ``auv-sitl`` in its own process on a free loopback
port and drives it with an independent pymavlink client (tests.support.sitl_harness.Client).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from auv_common.pressure import press_hpa_to_depth
from auv_lab.processes import Child, children
from tests.support.sitl_harness import (
    Client,
    final_stats,
    mavlink,
    output,
    start_sitl,
    write_config,
    write_scenario,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(30)]

FRAME_MS = 50
# Deep enough that nothing reaches the surface; no noise, so directions are clean.
DEEP = {
    "name": "deep",
    "duration_s": 600.0,
    "noise": False,
    "initial": {"depth_m": 20.0, "pitch_deg": 0.0, "speed_mps": 1.5},
    "events": [],
}
ID = mavlink


Start = Callable[..., tuple[Child, Client]]


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Start]:
    """Factory: start a lockstep SITL (scenario, mavlink overrides) and a connected client."""
    clients: list[Client] = []
    with children(tmp_path / "logs") as kids:

        def _start(
            scenario: dict[str, Any] | None = None,
            mavlink_cfg: dict[str, Any] | None = None,
            rates: dict[int, float] | None = None,
        ) -> tuple[Child, Client]:
            n = len(clients)
            scen = write_scenario(tmp_path / f"scenario{n}.yaml", scenario or DEEP)
            cfg = write_config(tmp_path / f"vehicle{n}.yaml", mavlink_cfg)
            args = ["--lockstep", "--config", str(cfg), "--scenario", str(scen)]
            child, port = start_sitl(kids, tmp_path / "logs", args, name=f"sitl{n}")
            client = Client(port)
            clients.append(client)
            client.connect()
            for msg_id, hz in (rates or {}).items():
                client.set_interval(msg_id, 1e6 / hz)
            return child, client

        yield _start
    for c in clients:
        c.close()


def _stop(child: Child) -> dict[str, int]:
    code = child.stop()
    assert code == 0, output(child)
    return final_stats(child)


def _first(frame: list[Any], mtype: str) -> Any:
    found = [m for m in frame if m.get_type() == mtype]
    assert found, f"no {mtype} in frame {[m.get_type() for m in frame]}"
    return found[0]


def test_every_frame_ends_with_system_time_and_advances_one_period_per_command(
    sitl: Start,
) -> None:
    child, client = sitl(
        rates={ID.MAVLINK_MSG_ID_ATTITUDE: 20, ID.MAVLINK_MSG_ID_SCALED_PRESSURE2: 20}
    )
    times = []
    for _ in range(40):
        frame = client.frame()
        assert frame[-1].get_type() == "SYSTEM_TIME"
        t_ms = frame[-1].time_boot_ms
        times.append(t_ms)
        stamped = [m.time_boot_ms for m in frame if hasattr(m, "time_boot_ms")]
        assert all(t == t_ms for t in stamped), "telemetry of a frame carries the frame time"
        client.set_servo(1500)
    assert times[0] == 0
    assert [b - a for a, b in itertools.pairwise(times)] == [FRAME_MS] * 39
    stats = _stop(child)
    assert stats["lockstep_timeouts"] == 0
    assert stats["cmd_set_servo"] >= 39  # the 40th may still be in flight at the stop


def test_waits_for_a_command_other_messages_do_not_end_the_wait_timeouts_counted(
    sitl: Start,
) -> None:
    child, client = sitl(mavlink_cfg={"lockstep_timeout_s": 0.4})
    assert client.frame()[-1].time_boot_ms == 0
    # Heartbeats and a rate request are handled while waiting but are not commands.
    client.heartbeat()
    client.set_interval(ID.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    early = client.collect_until(lambda ms: any(m.get_type() == "COMMAND_ACK" for m in ms))
    assert [m.command for _, m in early if m.get_type() == "COMMAND_ACK"] == [
        ID.MAV_CMD_SET_MESSAGE_INTERVAL
    ]
    assert not [m for _, m in early if m.get_type() == "SYSTEM_TIME"], "must still be waiting"
    # After the wall timeout the SITL integrates anyway and sends the next frame.
    assert client.frame(timeout_s=2.0)[-1].time_boot_ms == FRAME_MS
    client.set_servo(1500)
    assert client.frame()[-1].time_boot_ms == 2 * FRAME_MS
    stats = _stop(child)
    assert stats["lockstep_timeouts"] >= 1


def _fin_command(form: str, client: Client, positive: bool) -> None:
    if form == "DO_SET_SERVO":
        client.set_servo(1900 if positive else 1100)
    elif form == "RC_CHANNELS_OVERRIDE":
        client.rc_override(1900 if positive else 1100)
    else:
        client.set_actuator(1.0 if positive else -1.0)


def _run(client: Client, frames: int, command: Callable[[], None]) -> list[list[Any]]:
    out = []
    for _ in range(frames):
        out.append(client.frame())
        command()
    return out


@pytest.mark.parametrize("form", ["DO_SET_SERVO", "RC_CHANNELS_OVERRIDE", "DO_SET_ACTUATOR"])
def test_each_command_form_moves_the_fin_positive_is_nose_down_and_deeper(
    sitl: Start, form: str
) -> None:
    rates = {
        ID.MAVLINK_MSG_ID_ATTITUDE: 20,
        ID.MAVLINK_MSG_ID_SCALED_PRESSURE2: 20,
        ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 20,
    }
    child, client = sitl(rates=rates)
    frames = _run(client, 40, lambda: _fin_command(form, client, positive=True))
    servo = [_first(f, "SERVO_OUTPUT_RAW").servo9_raw for f in frames[2:]]
    assert servo[0] == 1900 and set(servo) == {1900}
    pitch_down = _first(frames[-1], "ATTITUDE").pitch
    assert pitch_down < -0.05, "positive elevator pitches the nose down"
    depth = [
        press_hpa_to_depth(_first(f, "SCALED_PRESSURE2").press_abs, 101325.0, 1.0)
        for f in (frames[1], frames[-1])
    ]
    assert depth[1] > depth[0] + 0.05, "nose down at speed goes deeper"
    frames = _run(client, 60, lambda: _fin_command(form, client, positive=False))
    assert _first(frames[-1], "SERVO_OUTPUT_RAW").servo9_raw == 1100
    assert _first(frames[-1], "ATTITUDE").pitch > pitch_down + 0.05, "negative pitches nose up"
    _stop(child)


def test_rc_override_from_a_foreign_sysid_is_ignored_and_the_gcs_one_times_out_to_trim(
    sitl: Start,
) -> None:
    child, client = sitl(
        mavlink_cfg={"lockstep_timeout_s": 0.3},
        rates={ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 20},
    )

    def foreign_then_hold() -> None:
        client.rc_override(1900, sysid=1, compid=191)  # the service's id, not the GCS's
        client.set_actuator(math.nan)  # NaN = unchanged: ends the wait, moves nothing

    frames = _run(client, 10, foreign_then_hold)
    # nothing has driven the elevator: its output reads 0, as ArduSub's before a command
    assert {_first(f, "SERVO_OUTPUT_RAW").servo9_raw for f in frames[1:]} == {0}
    # From the GCS id it is obeyed, and released to trim 3 s after the last one.
    t0 = client.frame()[-1].time_boot_ms
    client.rc_override(1900)  # this frame's command
    frames = _run(client, 70, lambda: client.set_actuator(math.nan))
    by_time = {f[-1].time_boot_ms - t0: _first(f, "SERVO_OUTPUT_RAW").servo9_raw for f in frames}
    assert by_time[FRAME_MS] == 1900
    assert by_time[3000 - FRAME_MS] == 1900
    assert by_time[3000] == 1500
    stats = _stop(child)
    assert stats["rc_override_foreign"] >= 10
    assert stats["rc_override_released"] == 1
    assert stats["lockstep_timeouts"] == 0


def test_do_set_servo_is_acked_and_held_without_timeout(sitl: Start) -> None:
    child, client = sitl(rates={ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 20})
    client.frame()
    client.set_servo(1700)
    frame = client.frame()
    acks = [
        m for m in frame if m.get_type() == "COMMAND_ACK" and m.command == ID.MAV_CMD_DO_SET_SERVO
    ]
    assert [(a.command, a.result) for a in acks] == [
        (ID.MAV_CMD_DO_SET_SERVO, ID.MAV_RESULT_ACCEPTED)
    ]
    assert acks[0].target_system == 1 and acks[0].target_component == 191
    frames = _run(client, 120, lambda: client.set_actuator(math.nan))  # 6 s, > RC timeout
    assert {_first(f, "SERVO_OUTPUT_RAW").servo9_raw for f in frames[1:]} == {1700}
    _stop(child)


def test_scenario_depth_target_is_sent_from_the_gcs_just_before_its_frame(sitl: Start) -> None:
    scenario = dict(DEEP, events=[{"time_s": 0.5, "kind": "depth_target", "depth_m": 12.5}])
    child, client = sitl(scenario=scenario)
    seen = []
    for _ in range(15):
        frame = client.frame()
        types = [m.get_type() for m in frame if m.get_type() != "COMMAND_ACK"]
        for m in frame:
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                seen.append((frame[-1].time_boot_ms, types.index(m.get_type()), m))
        client.set_servo(1500)
    assert len(seen) == 1
    t_ms, index, target = seen[0]
    assert t_ms == 500 and index == 0, "before the telemetry of the frame at the event's time"
    assert (target.get_srcSystem(), target.get_srcComponent()) == (255, 190)
    assert (target.target_system, target.target_component) == (1, 191)
    assert target.coordinate_frame == ID.MAV_FRAME_LOCAL_NED
    assert target.z == pytest.approx(12.5)
    assert not target.type_mask & ID.POSITION_TARGET_TYPEMASK_Z_IGNORE
    assert target.type_mask & ID.POSITION_TARGET_TYPEMASK_X_IGNORE
    _stop(child)


def test_link_loss_sends_nothing_and_integrates_without_waiting(sitl: Start) -> None:
    scenario = dict(DEEP, events=[{"time_s": 1.0, "kind": "link_loss", "duration_s": 1.0}])
    child, client = sitl(scenario=scenario)
    times = []
    for _ in range(25):
        times.append(client.frame()[-1].time_boot_ms)
        client.set_servo(1500)
    assert 950 in times and 2000 in times
    assert not [t for t in times if 950 < t < 2000]
    assert times[times.index(950) + 1] == 2000
    stats = _stop(child)
    assert stats["lockstep_timeouts"] == 0


def test_malformed_and_out_of_range_input_is_counted_and_survived(sitl: Start) -> None:
    child, client = sitl(
        mavlink_cfg={"lockstep_timeout_s": 0.3}, rates={ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 20}
    )
    client.frame()
    good = ID.MAVLink_command_long_message(1, 1, 183, 0, 9, 1600, 0, 0, 0, 0, 0).pack(
        ID.MAVLink(None, 1, 191)
    )
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x5A
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")  # no such message id in the dialect
    for junk in (b"", b"hello, vehicle", good[:9], good[:-3], bytes(bad_crc), bytes(unknown)):
        client.send_raw(junk)
    for _ in range(200):  # a flood must not stall the loop
        client.send_raw(b"\xfd\x09garbage")
    time.sleep(0.1)  # let it drain (beyond the socket buffer the kernel drops, as on a radio)
    client.set_servo(5000)  # clamped to max_us; ends the wait
    frame = client.frame()
    assert frame[-1].time_boot_ms == FRAME_MS
    assert _first(frame, "SERVO_OUTPUT_RAW").servo9_raw == 1900
    client.set_servo(math.nan)  # rejected (DENIED), fin held, but it ends the wait: no stall
    frame = client.frame()
    assert [(m.command, m.result) for m in frame if m.get_type() == "COMMAND_ACK"] == [
        (ID.MAV_CMD_DO_SET_SERVO, ID.MAV_RESULT_DENIED)
    ]
    assert _first(frame, "SERVO_OUTPUT_RAW").servo9_raw == 1900
    client.set_actuator(-7.0)  # clamped to -1
    assert _first(client.frame(), "SERVO_OUTPUT_RAW").servo9_raw == 1100
    client.set_interval(30, math.nan)
    client.rc_override(3000)  # from the GCS, clamped to max_us
    assert _first(client.frame(), "SERVO_OUTPUT_RAW").servo9_raw == 1900
    client.set_servo(1500)
    frames = _run(client, 3, lambda: client.set_servo(1500))
    assert _first(frames[-1], "SERVO_OUTPUT_RAW").servo9_raw == 1500, "still obeying"
    stats = _stop(child)
    for kind in (
        "rx_empty",
        "rx_bad_prefix",
        "rx_truncated",
        "rx_bad_crc",
        "rx_unknown_msgid",
        "pwm_out_of_range",
        "nonfinite_param",
        "normalized_out_of_range",
    ):
        assert stats[kind] >= 1, kind
    assert stats["rx_bad_prefix"] + stats["rx_truncated"] + stats["rx_bad_data"] >= 200
    assert stats["lockstep_timeouts"] == 0, "bad input never stalls a frame"
    log = output(child)
    assert log.count("bad input rx_bad_prefix") == 1, "logged once per kind"


def test_a_dropped_out_sensor_means_its_messages_are_not_sent(sitl: Start) -> None:
    scenario = dict(
        DEEP,
        events=[{"time_s": 0.2, "kind": "sensor_dropout", "sensor": "depth", "duration_s": 0.3}],
    )
    rates = {
        ID.MAVLINK_MSG_ID_ATTITUDE: 20,
        ID.MAVLINK_MSG_ID_SCALED_PRESSURE2: 20,
        ID.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20,
        ID.MAVLINK_MSG_ID_VFR_HUD: 20,
        ID.MAVLINK_MSG_ID_SYS_STATUS: 20,
    }
    child, client = sitl(scenario=scenario, rates=rates)
    frames = _run(client, 14, lambda: client.set_servo(1500))
    depth_msgs = {"SCALED_PRESSURE2", "GLOBAL_POSITION_INT", "VFR_HUD"}
    for f in frames[1:]:
        t_ms = f[-1].time_boot_ms
        types = {m.get_type() for m in f}
        health = _first(f, "SYS_STATUS").onboard_control_sensors_health
        pressure_ok = bool(health & ID.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
        assert "ATTITUDE" in types
        if 200 <= t_ms < 500:
            assert not types & depth_msgs, t_ms
            assert not pressure_ok
        else:
            assert depth_msgs <= types, t_ms
            assert pressure_ok
    _stop(child)


def test_a_fin_command_before_frame_0_is_discarded_and_counted(tmp_path: Path) -> None:
    """Vehicle time begins at frame 0: a command that reaches the SITL before it (here the
    very message that starts the scenario clock) answers no frame and moves no fin, so
    frame 0 is the same whichever message arrived first."""
    scen = write_scenario(tmp_path / "scenario.yaml", DEEP)
    args = ["--lockstep", "--scenario", str(scen)]
    with children(tmp_path / "logs") as kids:
        child, port = start_sitl(kids, tmp_path / "logs", args)
        deadline = time.monotonic() + 20.0
        while "waiting for the first message" not in output(child):
            assert time.monotonic() < deadline, output(child)
            time.sleep(0.05)
        with Client(port) as client:
            client.set_servo(1900)  # the first message: starts the clock, moves nothing
            frames = [client.frame()]
            client.set_interval(ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 1e6 / 20)
            for _ in range(3):
                client.set_servo(1700)  # frame k's command: acts from frame k + 1
                frames.append(client.frame())
            pwm = [[m.servo9_raw for m in f if m.get_type() == "SERVO_OUTPUT_RAW"] for f in frames]
            stats = _stop(child)
    assert stats["rx_fin_before_start"] == 1 and stats["cmd_set_servo"] == 3, stats
    assert 1900 not in {p for f in pwm for p in f}, pwm
    assert pwm[0] == [0], pwm  # frame 0: the output never driven
    assert pwm[1:] == [[1700]] * 3, pwm
