"""auv-sitl answers the parameter protocol like ArduSub for the pre-dive parameters, and
DO_SET_SERVO follows SERVOn_FUNCTION / REVERSED (sitl/fc_params.py, handlers/do_set_servo.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from auv_common.pressure import depth_to_press_hpa
from auv_lab.processes import children
from sitl.config import load_sitl_config
from sitl.fc_params import ParamTable
from tests.support.sitl_harness import Client, mavlink, start_sitl, write_config, write_scenario

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(30)]

AT_5M = {
    "name": "params",
    "duration_s": 600.0,
    "noise": False,
    "initial": {"depth_m": 5.0, "pitch_deg": 0.0, "speed_mps": 1.5},
    "events": [],
}


def _sitl(tmp_path: Path, overrides: dict[str, Any] | None = None, *args: str) -> Iterator[Client]:
    cfg = write_config(tmp_path / "vehicle.yaml", overrides)
    scen = write_scenario(tmp_path / "scen.yaml", AT_5M)
    with children(tmp_path / "logs") as kids:
        _, port = start_sitl(
            kids, tmp_path / "logs", ["--config", str(cfg), "--scenario", str(scen), *args]
        )
        with Client(port) as client:
            client.connect()
            yield client


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Client]:
    yield from _sitl(tmp_path)


def _read(client: Client, name: str) -> Any:
    client.send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    return client.wait_for("PARAM_VALUE", 3.0, lambda m: m.param_id == name)


def test_param_request_list_sends_every_parameter_once_with_ardupilot_types(sitl: Client) -> None:
    sitl.send(mavlink.MAVLink_param_request_list_message(1, 1))
    got: dict[str, Any] = {}
    while (m := sitl.wait_for("PARAM_VALUE", 2.0)) is not None:
        got[m.param_id] = m
    expected = len(ParamTable(load_sitl_config()))
    assert len(got) == expected == 16 * 5 + 5
    assert {m.param_count for m in got.values()} == {expected}
    assert sorted(m.param_index for m in got.values()) == list(range(expected))
    assert got["SERVO9_FUNCTION"].param_type == mavlink.MAV_PARAM_TYPE_INT16
    assert got["SERVO9_REVERSED"].param_type == mavlink.MAV_PARAM_TYPE_INT8
    assert got["BARO2_GND_PRESS"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert got["SERVO1_FUNCTION"].param_value == 33.0  # the propeller: Motor1
    assert (got["SERVO9_MIN"].param_value, got["SERVO9_TRIM"].param_value) == (1100.0, 1500.0)
    assert got["SERVO9_MAX"].param_value == 1900.0


def test_surface_pressure_is_the_vehicle_files_and_the_pressure_sensor_uses_it(
    sitl: Client,
) -> None:
    gnd = _read(sitl, "BARO2_GND_PRESS")
    assert gnd is not None and gnd.param_value == 102000.0  # not 101325
    assert _read(sitl, "BARO1_GND_PRESS").param_value == 102000.0
    assert _read(sitl, "BARO_SPEC_GRAV").param_value == 1.0
    sp2 = sitl.wait_for("SCALED_PRESSURE2", 3.0)
    assert sp2 is not None
    # about 5 m with no noise (it drifts up slowly): BARO2_GND_PRESS plus the water column,
    # within 2 hPa (2 cm); with 101325 Pa it would be 6.75 hPa lower
    assert sp2.press_abs == pytest.approx(depth_to_press_hpa(5.0, 102000.0, 1.0), abs=2.0)


def test_param_request_read_by_index_and_unknown_names_go_unanswered(sitl: Client) -> None:
    sitl.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", 40))
    m = sitl.wait_for("PARAM_VALUE", 3.0)
    assert m is not None and m.param_index == 40 and m.param_id == "SERVO9_FUNCTION"
    sitl.send(mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    assert sitl.wait_for("PARAM_VALUE", 1.0) is None


def test_param_set_answers_param_value_and_refuses_a_broken_pwm_range(sitl: Client) -> None:
    typ = mavlink.MAV_PARAM_TYPE_INT16
    sitl.send(mavlink.MAVLink_param_set_message(1, 1, b"SERVO9_TRIM", 1520.0, typ))
    m = sitl.wait_for("PARAM_VALUE", 3.0, lambda m: m.param_id == "SERVO9_TRIM")
    assert m is not None and m.param_value == 1520.0
    sitl.send(mavlink.MAVLink_param_set_message(1, 1, b"SERVO9_TRIM", 2000.0, typ))  # > MAX
    m = sitl.wait_for("PARAM_VALUE", 3.0, lambda m: m.param_id == "SERVO9_TRIM")
    assert m is not None and m.param_value == 1520.0  # refused: the unchanged value


def _ack(client: Client, pwm: int, servo: int = 9) -> Any:
    client.set_servo(pwm, servo)
    return client.wait_for("COMMAND_ACK", 3.0, lambda m: m.command == mavlink.MAV_CMD_DO_SET_SERVO)


def test_a_motor_function_on_servo9_refuses_do_set_servo_as_ardusub(tmp_path: Path) -> None:
    for client in _sitl(tmp_path, {"servo_function": 33}):
        client.set_servo(1600)
        got = [m for _, m in client.collect_until(
            lambda ms: {"COMMAND_ACK", "STATUSTEXT"} <= {m.get_type() for m in ms}
        )]  # fmt: skip
        acks = [m.result for m in got if m.get_type() == "COMMAND_ACK"]
        assert acks == [mavlink.MAV_RESULT_FAILED]
        texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
        assert texts == ["ServoRelayEvent: Channel 9 is already in use"]
        # an output that is free (function 0) is still accepted
        assert _ack(client, 1600, servo=10).result == mavlink.MAV_RESULT_ACCEPTED


def _pitch_rate_after(client: Client, pwm: int) -> float:
    """Change of pitch rate (rad/s, nose-up +) over 1.5 s after the elevator gets ``pwm``.

    At 1.5 m/s a positive fin pitches the vehicle nose down, so the sign of the response
    shows the sign of the fin the flight controller really drives.
    """
    client.collect(0.2)  # drop what is queued: the next ATTITUDE is current
    before = client.wait_for("ATTITUDE", 3.0)
    assert _ack(client, pwm).result == mavlink.MAV_RESULT_ACCEPTED
    client.collect(1.5)
    att = client.wait_for("ATTITUDE", 3.0)
    assert before is not None and att is not None
    return float(att.pitchspeed - before.pitchspeed)


@pytest.mark.parametrize("reversed_", [False, True])
def test_reversed_gives_the_fin_the_opposite_sign(tmp_path: Path, reversed_: bool) -> None:
    overrides = {"pwm": {"reversed": reversed_}}
    for client in _sitl(tmp_path, overrides):
        assert _read(client, "SERVO9_REVERSED").param_value == float(reversed_)
        rate = _pitch_rate_after(client, 1700)  # above trim: nose-down fin unless reversed
        assert (rate > 0.02) if reversed_ else (rate < -0.02), rate
        servo = client.wait_for("SERVO_OUTPUT_RAW", 3.0, lambda m: m.servo9_raw == 1700)
        assert servo is not None  # the output is the commanded PWM either way


def test_param_set_reversed_flips_the_next_command(tmp_path: Path) -> None:
    for client in _sitl(tmp_path):
        assert _pitch_rate_after(client, 1700) < -0.02
        client.send(
            mavlink.MAVLink_param_set_message(
                1, 1, b"SERVO9_REVERSED", 1.0, mavlink.MAV_PARAM_TYPE_INT8
            )
        )
        assert client.wait_for("PARAM_VALUE", 3.0, lambda m: m.param_id == "SERVO9_REVERSED")
        assert _pitch_rate_after(client, 1700) > 0.02  # the same PWM now pitches nose up


def test_output_channel_offset_moves_the_next_output_not_the_elevator(tmp_path: Path) -> None:
    for client in _sitl(tmp_path, {"output_channel_offset": 1}):
        assert _ack(client, 1700).result == mavlink.MAV_RESULT_ACCEPTED
        m = client.wait_for("SERVO_OUTPUT_RAW", 3.0, lambda m: m.servo10_raw == 1700)
        assert m is not None and m.servo9_raw == 0  # the elevator was never driven


def _ftp(client: Client, seq: int, opcode: int, *, size: int = 0, offset: int = 0,
         data: bytes = b"", session: int = 1) -> list[Any]:  # fmt: skip
    """One MAVFTP request to 1/1 from the GCS (255/190); its replies up to burst_complete."""
    from auv_common import ftp

    head = ftp.HEADER.pack(seq, session, opcode, size or len(data), 0, 0, 0, offset)
    body = (head + data).ljust(ftp.PAYLOAD_LEN, b"\0")
    client.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, body), 255, 190)
    out: list[Any] = []
    while True:
        m = client.wait_for("FILE_TRANSFER_PROTOCOL", 5.0)
        assert m is not None, out
        assert (m.target_system, m.target_component) == (255, 190)
        fields = ftp.HEADER.unpack_from(bytes(m.payload))
        reply = {"seq": fields[0], "opcode": fields[2], "size": fields[3], "burst": fields[5],
                 "offset": fields[7], "data": bytes(m.payload)[12 : 12 + fields[3]]}  # fmt: skip
        assert reply["seq"] == seq + 1
        out.append(reply)
        if opcode != ftp.OP_BURST_READ_FILE or reply["burst"] or reply["opcode"] == ftp.OP_NAK:
            return out


def test_the_parameters_are_served_by_mavftp_as_ardusub_serves_them(sitl: Client) -> None:
    """@PARAM/param.pck with each parameter's own type (MAVProxy's decoder reads it), the
    same table PARAM_VALUE gives; any other file refused at once."""
    import struct

    from MAVProxy.modules.lib.param_ftp import ftp_param_decode

    from auv_common import ftp

    (opened,) = _ftp(sitl, 0, ftp.OP_OPEN_FILE_RO, data=b"@PARAM/param.pck?withdefaults=1")
    assert opened["opcode"] == ftp.OP_ACK
    (size,) = struct.unpack("<I", opened["data"])
    content = b"".join(r["data"] for r in _ftp(sitl, 1, ftp.OP_BURST_READ_FILE, size=239)
                       if r["opcode"] == ftp.OP_ACK)  # fmt: skip
    assert len(content) == size
    decoded = ftp_param_decode(content)
    assert decoded is not None
    got = {name.decode(): (value, ptype) for name, value, ptype in decoded.params}
    assert got["SERVO9_MIN"] == (1100, 2) and got["SERVO9_REVERSED"] == (0, 1)  # int16, int8
    assert got["BARO_SPEC_GRAV"][1] == 4 and got["BARO_SPEC_GRAV"][0] == pytest.approx(1.0)
    assert got["SYSID_MYGCS"] == (255, 2)
    assert _read(sitl, "SERVO9_MIN").param_value == 1100.0
    assert len(got) == _read(sitl, "SERVO9_MIN").param_count
    (refused,) = _ftp(sitl, 2, ftp.OP_OPEN_FILE_RO, data=b"@SYS/uarts.txt", session=2)
    assert refused["opcode"] == ftp.OP_NAK and refused["data"] == bytes((ftp.ERR_FILE_NOT_FOUND,))
