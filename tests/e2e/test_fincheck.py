"""``autopilot fin-check`` against the real auv-sitl: a correct mapping, a reversed servo,
a motor function on SERVO9, a wrong channel, an armed vehicle (refused), and a flight
controller that lies: an output that moves mirrored, no COMMAND_ACK at all, NaN, inf and
absurd SERVO9_* values (its scenario's ``fc_param`` events)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest

from auv_lab.processes import children, console_script
from tests.support.sitl_harness import start_sitl, write_config, write_scenario

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


def _fin_check(
    tmp_path: Path, overrides: dict[str, Any], *extra: str, lies: list[dict] | None = None
) -> tuple[int, str]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    cfg = write_config(tmp_path / "vehicle.yaml", {"armed": False, **overrides})
    args = ["--config", str(cfg)]
    if lies:  # the flight controller reports these parameters so from the start
        events = [{"time_s": 0.0, "kind": "fc_param", **lie} for lie in lies]
        scen = write_scenario(tmp_path / "lies.yaml", {"duration_s": 120.0, "events": events})
        args += ["--scenario", str(scen)]
    with children(tmp_path / "logs") as kids:
        _, port = start_sitl(kids, tmp_path / "logs", args)
        argv = [*console_script("autopilot"), "fin-check", "--connect",
                f"udpout:127.0.0.1:{port}", *extra]  # fmt: skip
        done = subprocess.run(argv, capture_output=True, text=True, timeout=40, check=False)
    return done.returncode, done.stdout + done.stderr


def test_correct_mapping_is_consistent_and_exits_0(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {})
    assert code == 0, out
    assert "nose-down: DO_SET_SERVO 9 1600 -> ACCEPTED; SERVO_OUTPUT_RAW servo9 1600" in out
    assert "nose-up: DO_SET_SERVO 9 1400 -> ACCEPTED; SERVO_OUTPUT_RAW servo9 1400" in out
    assert out.splitlines()[-2] == "verdict: mapping consistent"


def test_reversed_servo_is_reported_reversed_and_exits_1(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {"pwm": {"reversed": True}})
    assert code == 1, out
    assert "SERVO9_REVERSED = 1, output.pwm.reversed = false" in out
    assert "verdict: reversed" in out


def test_motor_function_on_servo9_is_function_in_use_and_exits_1(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {"servo_function": 33})
    assert code == 1, out
    assert "DO_SET_SERVO 9 1600 -> FAILED" in out
    assert "ServoRelayEvent: Channel 9 is already in use" in out
    assert "verdict: servo function in use" in out


def test_command_landing_on_another_output_is_a_wrong_channel(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {"output_channel_offset": 1})
    assert code == 1, out
    # never driven, the elevator's output reads 0, as ArduSub's does
    assert "servo 9 output stayed at 0 us, not 1600 us; output 10 did" in out
    assert "verdict: wrong channel" in out


def test_armed_vehicle_is_refused_unless_declared_on_the_bench(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path / "a", {"armed": True})
    assert code == 2 and "the vehicle is armed" in out and "verdict" not in out, out
    code, out = _fin_check(tmp_path / "b", {"armed": True}, "--bench")
    assert code == 0 and "verdict: mapping consistent" in out, out


def test_an_output_that_moves_mirrored_is_reported_reversed_and_exits_1(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {"output_mirrored": True})
    assert code == 1, out
    assert "nose-down: DO_SET_SERVO 9 1600 us, servo 9 output 1400 us: mirrored about trim" in out
    assert "verdict: reversed" in out and "Traceback" not in out


def test_no_command_ack_at_all_is_no_answer_and_exits_2(tmp_path: Path) -> None:
    code, out = _fin_check(tmp_path, {"command_acks": False})
    assert code == 2, out
    assert "nose-down: DO_SET_SERVO 9 1600 -> no ack" in out
    assert "verdict: no answer" in out and "Traceback" not in out


@pytest.mark.parametrize(
    ("name", "value", "said"),
    [
        ("SERVO9_MAX", "inf", "SERVO9_MAX inf refused: not finite"),
        ("SERVO9_MIN", "nan", "SERVO9_MIN nan refused: not finite"),
        ("SERVO9_TRIM", "99999", "SERVO9_TRIM 99999 refused: outside [800, 2200] us"),
        ("SERVO9_REVERSED", "7", "SERVO9_REVERSED 7 refused: outside [0, 1]"),
    ],
)
def test_an_implausible_servo_parameter_is_a_bad_parameter_named_and_exits_1(
    tmp_path: Path, name: str, value: str, said: str
) -> None:
    code, out = _fin_check(tmp_path, {}, lies=[{"name": name, "value": value}])
    assert code == 1, out
    assert said in out and "verdict: bad parameter" in out, out
    assert "DO_SET_SERVO" not in out and "Traceback" not in out  # no motion commanded
