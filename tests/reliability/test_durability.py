"""Durability of the flight record: a ``kill -9`` loses at most the last
second, and a full disk or an unwritable record path is reported and never stops control."""

from __future__ import annotations

import os
import signal
import time

import pytest

from tests.support.flight import commands_out_of_limits

pytestmark = pytest.mark.e2e

HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""


def _commands(tap) -> list[tuple[float, float]]:
    """(wall time, PWM) of every DO_SET_SERVO the service put on the wire."""
    out = []
    for t, m in tap.service_messages():
        if m.get_type() == "COMMAND_LONG" and m.command == 183:  # MAV_CMD_DO_SET_SERVO
            out.append((t, m.param2))
    return out


@pytest.mark.timeout(60)
def test_sigkill_loses_at_most_the_last_second(rig, reliability) -> None:
    """Real time (wall clock): SIGKILL the service mid-run, then read the record."""
    scen = rig.scenario(HOLD, duration=120.0, noise=True, name="hold")
    sitl = rig.sitl(scen, lockstep=False)
    tap = rig.tap()
    svc = rig.service({"target_depth_m": 5.0}, port=tap.port, clock="wall")
    # run a few seconds of real flight, then kill -9 at a time that is not a flush boundary
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and len(_commands(tap)) < 20 * 4 + 7:
        time.sleep(0.05)
    cmds_before = _commands(tap)
    assert len(cmds_before) >= 80, svc.output()[-2000:]
    t_kill = time.monotonic()
    os.killpg(svc.pid, signal.SIGKILL)
    assert svc.wait(5) == -signal.SIGKILL
    time.sleep(0.2)  # anything still in flight on loopback reaches the tap
    cmds = [c for c in _commands(tap) if c[0] <= t_kill + 0.05]
    assert rig.stop(sitl) == 0

    lines = rig.record.read_text(encoding="utf-8", errors="replace").splitlines()
    assert lines, "nothing reached the record before the kill"
    import json

    bad = []
    for i, line in enumerate(lines):
        try:
            json.loads(line)
        except json.JSONDecodeError:
            bad.append(i)
    # every line is valid JSON except possibly a truncated last one
    assert bad in ([], [len(lines) - 1]), bad
    rows = rig.rows()
    t_first_cmd = cmds[0][0]
    alive_s = t_kill - t_first_cmd  # the service's tick time at the kill (t_s is since tick 0)
    lost_s = alive_s - rows[-1]["t_s"]
    lost_rows = len(cmds) - len(rows)
    reliability.add(
        "durability: kill -9 mid-run",
        inputs_tried=len(cmds),
        faults_injected=1,
        survived=not bad[:-1] and 0 <= lost_rows <= 22,
        commands_out_of_limits=sum(1 for _, pwm in cmds if not 1100 <= pwm <= 1900),
        records_lost=max(0, lost_rows),
        note=f"last row {lost_s:.2f}s before the kill, {lost_rows} of {len(cmds)} ticks lost",
    )
    assert 0 <= lost_rows <= 22, (len(cmds), len(rows))  # 1 s at 20 Hz, plus the tick in flight
    assert all(r["mode"] == "control" for r in rows[-10:])


def _run_with_record(rig, record, name: str):
    scen = rig.scenario(HOLD, duration=20.0, noise=False, name="hold")
    truth = rig.tmp / f"truth-{name}.jsonl"
    sitl = rig.sitl(scen, truth=truth, name=f"sitl-{name}")
    tap = rig.tap()
    svc = rig.service({"target_depth_m": 5.0}, port=tap.port, record=record, name=name)
    sitl.wait(60)
    code = rig.stop(svc)
    stats = rig.sitl_stats(sitl)
    texts = [m.text for _, m in tap.service_messages() if m.get_type() == "STATUSTEXT"]
    return code, stats, rig.truth_rows(truth), texts, svc


@pytest.mark.timeout(90)
@pytest.mark.parametrize("where", ["unwritable", "full"])
def test_a_failing_record_is_reported_and_control_goes_on(rig, reliability, where) -> None:
    """An unwritable record path (its parent is a regular file) or a full disk (/dev/full):
    the service says so (log + STATUSTEXT) and answers every frame with a command."""
    if where == "unwritable":
        blocker = rig.tmp / "not-a-dir"
        blocker.write_text("a file where the record's directory should be\n")
        record = blocker / "flight.jsonl"
    else:
        record = "/dev/full"
    code, stats, truth, texts, svc = _run_with_record(rig, record, where)
    counters = rig.service_counters(svc)
    errors = counters["service"].get("record_error", 0)
    tail = [r for r in truth if r["t_s"] >= 10.0]
    worst = max(abs(r["depth_m"] - 5.0) for r in tail)
    ok = (
        code == 0
        and stats["cmd_set_servo"] == stats["frames"]
        and stats["lockstep_timeouts"] == 0
        and worst < 0.1
    )
    reliability.add(
        f"durability: record {where}",
        inputs_tried=stats["frames"],
        faults_injected=1,
        survived=ok,
        commands_out_of_limits=commands_out_of_limits([], truth),
        records_lost=0,
        note=f"{errors} record errors counted; depth held within {worst:.3f} m",
    )
    assert code == 0, svc.output()[-3000:]
    # control never stopped: one command per frame, none late, depth held
    assert stats["cmd_set_servo"] == stats["frames"] and stats["lockstep_timeouts"] == 0, stats
    assert worst < 0.1
    # reported: counted, logged, and told to the ground station
    assert errors >= 1, counters
    assert any("record" in t.lower() for t in texts), texts
    assert any("flight record" in ev.get("event", "") for ev in rig.service_log(svc))
