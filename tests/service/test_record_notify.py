"""Flight record fields and flushing; sd_notify datagrams; structured log format."""

from __future__ import annotations

import io
import json
import math
import os
import socket
import time

import pytest

from autopilot import logs
from autopilot.record import FlightRecord
from autopilot.sdnotify import Notifier
from auv_common.record import FIELDS, read


def test_contract_fields_are_all_there() -> None:
    contract = [
        "t_s",
        "vehicle_time_s",
        "depth_m",
        "pitch_rad",
        "pitch_rate_radps",
        "target_depth_m",
        "ref_depth_m",
        "ref_pitch_rad",
        "elevator_cmd_rad",
        "elevator_applied_rad",
        "s",
        "a1",
        "a2",
        "b",
        "pred_error",
        "law_scale",
        "drift_mps",
        "controller",
        "mode",
        "failsafe_reason",
        "lateness_s",
        "fallback",
        "identifier_change",
        "speed_mps",
        "authority_health",
        "authority_effectiveness",
        "missed",
        "rejected",
        "command_fate",
        "input_event",
    ]  # docs/contracts.md section 5, in order
    assert list(FIELDS) == contract


def test_rows_have_every_field_nan_as_null_and_reach_the_file_within_flush_s(tmp_path) -> None:
    path = tmp_path / "r.jsonl"
    rec = FlightRecord(str(path), flush_s=0.1)
    rec.write({"t_s": 0.0, "depth_m": math.nan, "mode": "failsafe", "failsafe_reason": "x"})
    rec.write({"t_s": 0.05, "depth_m": 1.0, "mode": "control"})
    deadline = time.monotonic() + 5.0  # 0.1 s unless the machine is very loaded
    while len(path.read_text().splitlines()) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    lines = path.read_text().splitlines()
    assert len(lines) == 2  # written by the writer thread without close()
    first = json.loads(lines[0])
    assert list(first) == list(FIELDS) and first["depth_m"] is None
    assert math.isnan(read(str(path))[0]["depth_m"])
    with pytest.raises(KeyError, match="bogus"):
        rec.write({"bogus": 1})
    rec.close()
    assert rec.rows == 2 and len(read(path)) == 2


def test_sd_notify_sends_ready_once_and_rate_limited_watchdog(tmp_path) -> None:
    addr = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(addr)
    listener.settimeout(1.0)
    env = {"NOTIFY_SOCKET": addr, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    n = Notifier(env)
    assert n.enabled and n.watchdog_s == 2.0 and n.ping_every_s == 0.5
    n.ready("ok")
    n.ready("again")
    n.watchdog(10.0)
    n.watchdog(10.1)  # too soon: not sent
    n.watchdog(10.6)
    got = [listener.recv(256).decode() for _ in range(3)]
    assert got == ["READY=1\nSTATUS=ok", "WATCHDOG=1", "WATCHDOG=1"]
    listener.setblocking(False)
    with pytest.raises(BlockingIOError):
        listener.recv(256)
    n.close()
    listener.close()


def test_sd_notify_is_a_no_op_outside_systemd_and_ignores_other_pids() -> None:
    n = Notifier({})
    assert not n.enabled and not n.notify("READY=1")
    other = Notifier({"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"})
    assert other.watchdog_s is None


def test_logs_are_json_lines_when_not_a_tty() -> None:
    out = io.StringIO()
    logs.configure("info", stream=out)
    logs.get("test").info("hello", depth_m=1.5)
    logs.get("test").debug("hidden")
    lines = out.getvalue().splitlines()
    assert len(lines) == 1
    obj = json.loads(lines[0])
    assert obj["event"] == "hello" and obj["depth_m"] == 1.5 and obj["level"] == "info"
    assert "timestamp" in obj
