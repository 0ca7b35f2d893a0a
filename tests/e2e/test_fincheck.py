"""``autopilot fin-check`` against the real auv-sitl: a correct mapping, a reversed servo,
a motor function on SERVO9, a wrong channel, and an armed vehicle (refused)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest

from auv_common.processes import children, console_script
from tests.support.sitl_harness import start_sitl, write_config

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


def _fin_check(tmp_path: Path, overrides: dict[str, Any], *extra: str) -> tuple[int, str]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    cfg = write_config(tmp_path / "vehicle.yaml", {"armed": False, **overrides})
    with children(tmp_path / "logs") as kids:
        _, port = start_sitl(kids, tmp_path / "logs", ["--config", str(cfg)])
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
