"""The service on a serial link: auv-sitl serves a pty (``--listen serial:pty``) and the
service opens it as a flight controller's UART (``--connect /dev/pts/N,921600``)."""

from __future__ import annotations

import math
import os
import re
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from auv_common.record import read_columns
from auv_lab.metrics import compute_metrics
from auv_lab.processes import Child, children, console_script, start, wait_for
from sitl.scenario import disturbance_times_s, load_scenario

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "config" / "scenarios" / "paper.yaml"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _pty_device(sitl: Child, timeout_s: float = 10.0) -> str:
    """The device path the SITL printed (``auv-sitl: serial pty /dev/pts/N``)."""
    found: list[str] = []

    def printed() -> bool:
        m = re.search(r"auv-sitl: serial pty (/dev/pts/\d+)", sitl.output())
        if m:
            found.append(m.group(1))
        return bool(m)

    assert wait_for(printed, timeout_s), sitl.output()[-2000:]
    return found[0]


def _service(kids: list[Child], tmp: Path, connect: str, clock: str, name: str) -> Child:
    argv = [*console_script("autopilot"), "run", "--connect", connect, "--clock", clock,
            "--record", str(tmp / f"{name}.jsonl")]  # fmt: skip
    return start(kids, name, argv, tmp)


def _stats(child: Child) -> dict[str, Any]:
    import json

    for line in reversed(child.output().splitlines()):
        if line.startswith("auv-sitl stats "):
            return dict(json.loads(line[len("auv-sitl stats ") :]))
    raise AssertionError(child.output()[-2000:])


def _fly_paper(tmp: Path, kids: list[Child], serial: bool) -> tuple[dict[str, Any], Any]:
    name = "pty" if serial else "udp"
    sitl_args = ["--lockstep", "--scenario", str(PAPER), "--seed", "3"]
    if serial:
        sitl = start(kids, f"sitl_{name}", [*console_script("auv-sitl"), "--listen",
                     "serial:pty", *sitl_args], tmp)  # fmt: skip
        connect = f"{_pty_device(sitl)},921600"
    else:
        from auv_lab.processes import free_udp_port

        port = free_udp_port()
        sitl = start(kids, f"sitl_{name}", [*console_script("auv-sitl"), "--listen",
                     f"udpin:127.0.0.1:{port}", *sitl_args], tmp)  # fmt: skip
        connect = f"udpout:127.0.0.1:{port}"
    svc = _service(kids, tmp, connect, "vehicle", f"svc_{name}")
    assert sitl.wait(180) == 0, sitl.output()[-2000:]
    svc.signal(signal.SIGTERM)
    assert svc.wait(10) == 0, svc.output()[-2000:]
    rec = read_columns(tmp / f"svc_{name}.jsonl")
    return _stats(sitl), compute_metrics(rec, disturbance_times_s(load_scenario(PAPER)))


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_paper_scenario_in_lockstep_over_the_pty_as_over_udp(tmp_path: Path) -> None:
    with children(tmp_path / "logs") as kids:
        pty_stats, pty_m = _fly_paper(tmp_path, kids, serial=True)
        udp_stats, udp_m = _fly_paper(tmp_path, kids, serial=False)
    for stats in (pty_stats, udp_stats):
        # every frame answered by one DO_SET_SERVO, none waited for in vain
        assert stats["lockstep_timeouts"] == 0, stats
        assert stats["cmd_set_servo"] == stats["frames"] == 1000, stats
        assert stats["rx_bad_crc"] == stats["rx_bad_data"] == 0, stats
    # the same flight: lockstep, the same seed and the same messages -> the same metrics
    for key in ("settling_time_s", "overshoot_m", "steady_rms_before_m", "steady_rms_final_m",
                "recovery_time_s"):  # fmt: skip
        a, b = getattr(pty_m, key), getattr(udp_m, key)
        print(f"{key}: pty {a:.4f} udp {b:.4f}")
        assert math.isfinite(a) and a == pytest.approx(b, rel=0.02, abs=0.005), (key, a, b)


def _row(line: str) -> dict[str, Any] | None:
    """One record line (None for the partial last line of a file still being written)."""
    import json

    try:
        return dict(json.loads(line))
    except ValueError:
        return None


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_unplugged_serial_device_failsafe_no_busy_loop_and_replugged_by_its_name(
    tmp_path: Path,
) -> None:
    tty = tmp_path / "ttyACM0"  # the stable name; re-pointed to a new pty on "replug"
    with children(tmp_path / "logs") as kids:
        argv = [*console_script("auv-sitl"), "--listen", "serial:pty", "--pty-link", str(tty)]
        sitl1 = start(kids, "sitl1", argv, tmp_path)
        _pty_device(sitl1)
        svc = _service(kids, tmp_path, f"{tty},921600", "wall", "svc")
        record = tmp_path / "svc.jsonl"

        def modes() -> list[str]:
            if not record.exists():
                return []
            lines = record.read_text().splitlines()
            return [str(row["mode"]) for row in map(_row, lines) if row and "mode" in row]

        assert wait_for(lambda: modes()[-20:].count("control") == 20, 30), svc.output()[-2000:]
        sitl1.signal(signal.SIGTERM)  # the flight controller's USB adapter is unplugged
        assert sitl1.wait(10) == 0
        assert wait_for(lambda: "serial device gone" in svc.output(), 5), svc.output()[-2000:]
        n_before = len(modes())
        c0, t0 = _cpu_s(svc.proc.pid), time.monotonic()
        time.sleep(5.0)
        share = (_cpu_s(svc.proc.pid) - c0) / (time.monotonic() - t0)
        gone_modes = modes()[n_before:]
        assert gone_modes and all(m == "failsafe" for m in gone_modes[-40:]), gone_modes[-5:]
        sitl2 = start(kids, "sitl2", argv, tmp_path)  # a new adapter, the same name
        _pty_device(sitl2)
        assert wait_for(lambda: "serial device back" in svc.output(), 10), svc.output()[-2000:]
        assert wait_for(lambda: modes()[-20:].count("control") == 20, 30), svc.output()[-2000:]
        svc.signal(signal.SIGTERM)
        assert svc.wait(10) == 0
    out = svc.output()
    assert out.count("serial device gone") == 1, out[-3000:]  # one line, not one per read
    print(f"service CPU while the device was gone: {share * 100:.1f} % of a core")
    assert share < 0.05, share  # a few % of a core (a loop retrying without waiting: ~97 %)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_flight_controller_that_stops_reading_its_uart_is_no_actuation_within_a_second(
    tmp_path: Path,
) -> None:
    """The SITL on a pty stops reading for 5 s from 6 s on (``read_stall``) while its
    telemetry keeps flowing, in lockstep at 20 Hz: the DO_SET_SERVO ACKs stop, and after
    ``actuation.ack_timeout_ticks`` (10 ticks, 0.5 s) every tick is ``no_actuation``
    (unanswered) until the SITL reads its backlog and answers; one WARNING, one CRITICAL
    after 3 s, back to control announced."""
    import yaml

    from tests.e2e.test_command_fate_mavlink import statustexts, tlog_messages

    stall_s, length_s, frame_s = 6.0, 5.0, 0.05
    scen = tmp_path / "stall.yaml"
    scen.write_text(yaml.safe_dump({
        "name": "read-stall", "duration_s": 16.0, "noise": True,
        "initial": {"depth_m": 5.0, "pitch_deg": 0.0, "speed_mps": 1.5},
        "events": [{"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
                   {"time_s": stall_s, "kind": "read_stall", "duration_s": length_s}],
    }))  # fmt: skip
    tlog = tmp_path / "stall.tlog"
    cfg = tmp_path / "svc.yaml"
    cfg.write_text(yaml.safe_dump({"target_depth_m": 5.0, "record": {"tlog": str(tlog)}}))
    with children(tmp_path / "logs") as kids:
        sitl = start(kids, "sitl", [*console_script("auv-sitl"), "--listen", "serial:pty",
                     "--lockstep", "--scenario", str(scen)], tmp_path)  # fmt: skip
        argv = [*console_script("autopilot"), "run", "--config", str(cfg), "--connect",
                f"{_pty_device(sitl)},921600", "--clock", "vehicle",
                "--record", str(tmp_path / "svc.jsonl")]  # fmt: skip
        svc = start(kids, "svc", argv, tmp_path)
        assert sitl.wait(150) == 0, sitl.output()[-2000:]
        svc.signal(signal.SIGTERM)
        assert svc.wait(10) == 0, svc.output()[-2000:]
    stats = _stats(sitl)
    assert stats["frames_read_stalled"] == round(length_s / frame_s), stats
    from auv_common.record import read

    rows = read(tmp_path / "svc.jsonl")
    t, mode = [r["t_s"] for r in rows], [r["mode"] for r in rows]
    fate, reason = [r["command_fate"] for r in rows], [r["failsafe_reason"] for r in rows]
    before = [m for ts, m in zip(t, mode, strict=True) if 2.0 <= ts < stall_s]
    assert before and set(before) == {"control"}, set(before)
    first = next(ts for ts, m in zip(t, mode, strict=True) if m == "no_actuation")
    detection_s = first - stall_s
    # the command of the tick at stall_s is the first one left unread: ten ticks later
    assert detection_s == pytest.approx(10 * frame_s, abs=1e-6)
    stalled = [i for i, ts in enumerate(t) if first <= ts < stall_s + length_s]
    assert stalled and all(mode[i] == "no_actuation" for i in stalled)
    assert all(fate[i] == "unanswered" and "no COMMAND_ACK for" in reason[i] for i in stalled)
    after = [m for ts, m in zip(t, mode, strict=True) if ts >= stall_s + length_s + 2 * frame_s]
    assert after and set(after) == {"control"}, set(after)
    texts = [(s, x) for s, x in statustexts(tlog_messages(tlog))
             if x.startswith(("No actuation", "Actuation back"))]  # fmt: skip
    sev = [s for s, _ in texts]
    assert sev == [4, 2, 5], texts  # WARNING, CRITICAL (3 s later), NOTICE
    assert texts[0][1] == "No actuation: no COMMAND_ACK for 10 commands"
    print(f"\nread stall {stall_s}-{stall_s + length_s} s over the pty: no_actuation from "
          f"{first:.2f} s (+{detection_s:.2f} s), {len(stalled)} ticks")  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_serial_device_missing_at_start_is_waited_for_and_flown_when_it_appears(
    tmp_path: Path,
) -> None:
    """`autopilot run` on a serial path that does not exist yet (the flight controller's
    USB comes up after the companion computer's services): it does not exit, it says it is
    waiting (again every 5 s), it stays in the safe position, and when the device appears
    under that name it flies."""
    tty = tmp_path / "ttyACM0"
    with children(tmp_path / "logs") as kids:
        svc = _service(kids, tmp_path, f"{tty},921600", "wall", "svc")
        assert wait_for(lambda: "serial device missing at start" in svc.output(), 30), svc.output()[
            -2000:
        ]
        waiting = "still waiting for the serial device"
        assert wait_for(lambda: waiting in svc.output(), 30), svc.output()[-2000:]
        assert svc.poll() is None, svc.output()[-2000:]  # still running, not exit 1
        argv = [*console_script("auv-sitl"), "--listen", "serial:pty", "--pty-link", str(tty)]
        sitl = start(kids, "sitl", argv, tmp_path)  # the device appears
        _pty_device(sitl)
        assert wait_for(lambda: "serial device back" in svc.output(), 10), svc.output()[-2000:]
        record = tmp_path / "svc.jsonl"

        def modes() -> list[str]:
            lines = record.read_text().splitlines() if record.exists() else []
            return [str(row["mode"]) for row in map(_row, lines) if row and "mode" in row]

        assert wait_for(lambda: modes()[-20:].count("control") == 20, 30), svc.output()[-2000:]
        svc.signal(signal.SIGTERM)
        assert svc.wait(10) == 0, svc.output()[-2000:]
    out = svc.output()
    assert out.count("serial device missing at start") == 1, out[-3000:]
    assert "Traceback" not in out and "cannot start" not in out, out[-3000:]
    before = modes()[: modes().index("control")]
    assert before and all(m != "control" for m in before)  # safe until the device came
