"""The service against auv-sitl in lockstep (design §6.4, contracts 4), over real UDP."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_lab.processes import wait_for
from tests.support.flight import Flight

pytestmark = pytest.mark.e2e


def _summary(rows: list[dict]) -> str:
    return "\n".join(
        f"{r['t_s']:.2f} z={r['depth_m']:.3f} tgt={r['target_depth_m']} "
        f"el={r['elevator_cmd_rad']:.3f} {r['mode']} {r['failsafe_reason']}"
        for r in rows[:: max(1, len(rows) // 40)]
    )


FORM_STAT = {"servo": "cmd_set_servo", "rc_override": "cmd_rc_override"}
FORM_STAT["actuator"] = "cmd_set_actuator"


@pytest.mark.timeout(60)
@pytest.mark.parametrize("form", ["servo", "rc_override", "actuator"])
def test_holds_a_depth_target_one_command_per_frame(loop, tools, form: str) -> None:
    sitl = loop.sitl(tools.scenarios / "hold.yaml", "--duration", "20")
    tlog = loop.tmp / "traffic.tlog"
    svc = loop.service(
        config={"target_depth_m": 5.0, "output": {"form": form}, "record": {"tlog": str(tlog)}}
    )
    assert tools.finish(sitl, svc, 40) == 0, svc.output()[-3000:]
    stats = tools.sitl_stats(sitl)
    rows = [r for r in loop.rows() if r["t_s"] <= 20.0 and not math.isnan(r["depth_m"])]
    # exactly one elevator command per frame, in the configured form, none late; the SITL
    # (an independent decoder) accepted them: RC override only from the GCS sysid 255
    assert stats["lockstep_timeouts"] == 0
    assert stats[FORM_STAT[form]] == stats["frames"], stats
    assert stats["rc_override_foreign"] == 0
    assert stats["sim_fin_nonfinite_ignored"] == 0
    controlled = [r for r in rows if r["mode"] == "control"]
    assert len(controlled) >= len(rows) - 3, _summary(rows)
    # every command's fate known and good: acknowledged (servo, actuator), or echoed by
    # SERVO_OUTPUT_RAW (RC override has no ACK); never a bad fate on a healthy vehicle
    good = "echoed" if form == "rc_override" else "accepted"
    assert all(r["command_fate"] == good for r in controlled), {r["command_fate"] for r in rows}
    assert not any(r["mode"] == "no_actuation" for r in rows)
    tail = [r for r in rows if r["t_s"] >= 10.0]
    assert tail and max(abs(r["depth_m"] - 5.0) for r in tail) < 0.1, _summary(rows)
    assert all(abs(r["elevator_cmd_rad"]) <= math.radians(20) + 1e-9 for r in rows)
    # contract fields present in every row
    assert {"t_s", "s", "a1", "a2", "b", "pred_error", "lateness_s"} <= set(rows[0])
    assert "stopped" in svc.output()
    # the .tlog holds both directions and mavlogdump.py reads it
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).with_name("mavlogdump.py")), "--types",
         "SYSTEM_TIME,COMMAND_LONG,RC_CHANNELS_OVERRIDE", str(tlog)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("SYSTEM_TIME {") >= stats["frames"]
    sent = "RC_CHANNELS_OVERRIDE {" if form == "rc_override" else "COMMAND_LONG {"
    assert dump.stdout.count(sent) >= stats["frames"]


@pytest.mark.timeout(60)
def test_dropout_goes_safe_within_stale_plus_one_tick_and_resumes(loop, tools) -> None:
    scen = tools.scenario_file(
        loop.tmp,
        "name: dropout-short\nduration_s: 14.0\nnoise: true\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\n"
        "events:\n"
        "  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}\n"
        "  - {time_s: 6.0, kind: sensor_dropout, sensor: all, duration_s: 2.0}\n",
    )
    sitl = loop.sitl(scenario=scen)
    stale_s, period_s = 0.5, 0.05
    svc = loop.service(
        config={"target_depth_m": 5.0, "failsafe": {"stale_s": stale_s, "safe_mode": "nose_up"}}
    )
    assert tools.finish(sitl, svc, 40) == 0, svc.output()[-3000:]
    rows = [r for r in loop.rows() if r["t_s"] <= 14.0]
    first_bad = next(r for r in rows if r["mode"] == "failsafe" and r["t_s"] > 1.0)
    assert 6.0 < first_bad["t_s"] <= 6.0 + stale_s + period_s + 1e-6, _summary(rows)
    assert "stale" in first_bad["failsafe_reason"]
    safe = [r for r in rows if 6.0 + stale_s + period_s < r["t_s"] < 8.0]
    assert safe and all(r["mode"] == "failsafe" for r in safe)
    assert all(r["elevator_cmd_rad"] == pytest.approx(-math.radians(5), abs=0.002) for r in safe)
    back = [r for r in rows if r["t_s"] > 8.5]
    assert back and all(r["mode"] == "control" for r in back), _summary(rows)
    assert max(abs(r["depth_m"] - 5.0) for r in rows if r["t_s"] > 12.0) < 0.25
    out = svc.output()
    assert "failsafe" in out and "failsafe cleared" in out


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_gcs_target_and_param_set_through_a_router(loop, tools, hub_factory) -> None:
    """A pymavlink GCS next to the service on a router: a depth target is followed, and
    PARAM_SET LAW_ELEV_LIM (deg) changes what the elevator does."""
    from pymavlink import mavutil

    from autopilot.link import mavlink

    scen = tools.scenario_file(
        loop.tmp,
        "name: free\nduration_s: 240.0\nnoise: false\n"
        "initial: {depth_m: 2.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n",
    )
    hub = hub_factory(loop.sitl_port)
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{hub.port}", source_system=255, source_component=190
    )
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        # The GCS talks to the service first; the vehicle joins afterwards, so the lockstep
        # run (~100x real time) does not race the GCS.
        svc = loop.service(port=hub.port, config={"target_depth_m": 2.0})

        def wait(kind: str, cond, timeout_s: float = 15.0):
            import time

            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                m = gcs.recv_match(type=kind, blocking=True, timeout=0.5)
                if m is not None and cond(m):
                    return m
            raise AssertionError(f"no {kind}; service log:\n{svc.output()[-2000:]}")

        wait("HEARTBEAT", lambda m: m.get_srcComponent() == 191)
        gcs.mav.param_set_send(1, 191, b"LAW_ELEV_LIM", 10.0, mavlink.MAV_PARAM_TYPE_REAL32)
        wait(
            "PARAM_VALUE", lambda m: m.param_id == "LAW_ELEV_LIM" and abs(m.param_value - 10) < 1e-4
        )
        mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
        gcs.mav.set_position_target_local_ned_send(
            0, 1, 191, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 8.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
        wait("POSITION_TARGET_LOCAL_NED", lambda m: abs(m.z - 8.0) < 1e-6)
        sitl = loop.sitl(scenario=scen)
        assert tools.finish(sitl, svc, 60) == 0
    finally:
        gcs.close()
    rows = [r for r in loop.rows() if not math.isnan(r["depth_m"])]
    after = [r for r in rows if r["target_depth_m"] == 8.0 and r["mode"] == "control"]
    assert after, _summary(rows)
    t_adopt = after[0]["t_s"]
    # PARAM_SET took effect before the step: the elevator never exceeds 10 deg, and the step
    # demands enough that the new limit is actually reached
    peak = max(abs(r["elevator_cmd_rad"]) for r in after)
    assert math.radians(9.9) <= peak <= math.radians(10.0) + 1e-9, _summary(after)
    # the GCS target is followed: within 0.2 m of 8 m and staying there
    assert after[0]["depth_m"] < 2.5  # the step starts from the initial 2 m
    settled = [r for r in after if r["t_s"] > t_adopt + 150.0]
    assert settled and max(abs(r["depth_m"] - 8.0) for r in settled) < 0.2, _summary(after)


@pytest.mark.timeout(90)
def test_vehicle_reboot_rates_are_requested_again_and_control_resumes(loop, tools) -> None:
    scen = tools.scenario_file(
        loop.tmp,
        "name: reboot\nduration_s: 10.0\nnoise: false\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n",
    )
    first = loop.sitl(scenario=scen, name="sitl-1")
    svc = loop.service(config={"target_depth_m": 5.0})
    first.wait(40)
    # the "flight controller" reboots: a new one on the same port, time_boot_ms from 0 again
    second = loop.sitl(scenario=scen, name="sitl-2")
    second.wait(40)
    svc.signal(signal.SIGTERM)
    assert svc.wait(10) == 0
    again = tools.sitl_stats(second)
    assert again["cmd_set_message_interval"] >= 3, again  # asked for its rates again
    assert again["lockstep_timeouts"] <= 2, again
    out = svc.output()
    assert "vehicle restart" in out or "vehicle heartbeat lost" in out
    rows = loop.rows()
    # both flights are in the record (vehicle time starts again) and both were controlled
    back = next(i for i in range(1, len(rows)) if rows[i]["t_s"] < rows[i - 1]["t_s"] - 1.0)
    second_flight = [r for r in rows[back:] if r["t_s"] > 2.0 and not math.isnan(r["depth_m"])]
    assert second_flight and all(r["mode"] == "control" for r in second_flight), _summary(
        rows[back:]
    )


# Columns that hold wall-clock time (how late the tick started after its frame arrived).
WALL_CLOCK_COLUMNS = frozenset({"lateness_s"})


def _vehicle_columns(row: dict) -> dict:
    """A record row without its wall-clock columns, NaN as None (NaN != NaN)."""
    return {
        k: None if isinstance(v, float) and math.isnan(v) else v
        for k, v in row.items()
        if k not in WALL_CLOCK_COLUMNS
    }


@pytest.mark.timeout(120)
def test_two_lockstep_runs_with_one_seed_give_the_same_flight_record(loop, tools) -> None:
    """Same code, seed and config: the same record, row for row, whatever the start-up
    timing (every column but the wall-clock lateness). The first run starts the SITL
    first; the second starts the service first and the SITL 0.3 s after it: the service's
    first heartbeat and requests went nowhere. (A link timeout longer than the SITL's
    start-up keeps the service from ticking on its timeout before the first frame: those
    ticks would be the second run's own history.) A noisy depth step: the rows carry
    sensor noise, estimates and commands."""
    scen = tools.scenario_file(
        loop.tmp,
        "duration_s: 6.0\nnoise: true\ninitial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\n"
        "events:\n  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}\n"
        "  - {time_s: 1.0, kind: depth_target, depth_m: 6.0}\n",
    )
    config = {"failsafe": {"link_timeout_s": 10.0}}
    records = []
    for name, service_first in (("sitl-first", False), ("service-first", True)):
        run = Flight(loop.tmp / name, loop.started)
        run.tmp.mkdir()
        if service_first:
            svc = run.service(config=config, name=f"autopilot-{name}")
            wait_for(lambda out=svc.output: '"event": "started"' in out(), 30.0)
            time.sleep(0.3)
        sitl = run.sitl(scen, "--seed", "11", name=f"sitl-{name}")
        if not service_first:
            svc = run.service(config=config, name=f"autopilot-{name}")
        assert tools.finish(sitl, svc, 60) == 0, svc.output()[-3000:]
        assert tools.sitl_stats(sitl)["lockstep_timeouts"] == 0
        rows = [r for r in run.rows() if not r["failsafe_reason"].startswith("no vehicle frame")]
        records.append([_vehicle_columns(r) for r in rows])
    first, second = records
    times = [{r["t_s"] for r in rows} for rows in records]
    assert len(first) == len(second) >= 100, sorted(times[0] ^ times[1])
    assert sum(r["mode"] == "control" for r in first) >= len(first) - 5
    assert max(r["depth_m"] or 0.0 for r in first) > 5.5  # the step was flown
    pairs = enumerate(zip(first, second, strict=True))
    diffs = [(i, k) for i, (a, b) in pairs for k in a if a[k] != b.get(k)]
    assert not diffs, [(i, k, first[i][k], second[i][k]) for i, k in diffs[:10]]
