"""Watchdog: a stalled tick stops the WATCHDOG=1 pings while the process
lives on, and the unit's settings get it killed and restarted, after which the pings and
the elevator commands resume.

systemd is not PID 1 here, so the unit is proven in two ways: its settings are parsed
from ``systemd/autopilot.service`` (and ``systemd-analyze verify`` must accept it), and a
small supervisor in this test emulates the parts of systemd's semantics the watchdog needs,
with the values read from that file: ``Type=notify`` (wait for READY=1), ``NotifyAccess=main``
(only datagrams whose SCM_CREDENTIALS pid is the main process count), ``WatchdogSec``
(armed after READY; no WATCHDOG=1 for that long -> ``WatchdogSignal``, SIGABRT by default),
``Restart=on-failure`` and ``RestartSec``. What it does not emulate: cgroups, the journal,
``StartLimitBurst``, the hardening options; those only a real systemd exercises.
"""

from __future__ import annotations

import json
import math
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from autopilot.link import mavlink
from auv_lab.processes import children, free_udp_port, start
from tests.support.flight import commands_out_of_limits, service_argv, sitl_argv
from tests.support.udp_relay import UdpRelay

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "systemd" / "autopilot.service"


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit file as {section: {key: [values in order]}} (comments dropped)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            out.setdefault(section, {})
            continue
        key, _, value = line.partition("=")
        out[section].setdefault(key.strip(), []).append(value.strip())
    return out


def seconds(text: str) -> float:
    """A systemd time span such as ``2s``, ``500ms``, ``1min`` or a bare number (seconds)."""
    units = {"ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0, "us": 1e-6}
    for suffix in sorted(units, key=len, reverse=True):
        if text.endswith(suffix) and text[: -len(suffix)].replace(".", "").isdigit():
            return float(text[: -len(suffix)]) * units[suffix]
    return float(text)


@pytest.mark.e2e
def test_unit_file_has_the_watchdog_settings_and_systemd_accepts_it() -> None:
    svc = parse_unit(UNIT)["Service"]
    assert svc["Type"] == ["notify"]
    assert svc["NotifyAccess"] == ["main"]  # only the python process itself may ping
    assert 0.5 <= seconds(svc["WatchdogSec"][0]) <= 10
    assert svc["Restart"] == ["on-failure"]  # a watchdog timeout counts as a failure
    assert seconds(svc["RestartSec"][0]) <= 5
    assert "WatchdogSignal" not in svc or svc["WatchdogSignal"] == ["SIGABRT"]
    assert any(" run " in f" {cmd} " for cmd in svc["ExecStart"])
    # the stall hook is config-only: no MAVLink parameter reaches debug.*
    from autopilot.config import load
    from autopilot.gcs import build_params

    cfg = load(REPO / "config" / "autopilot.yaml")
    assert cfg.debug.stall_tick_after_s is None
    assert not [d for d in build_params(cfg) if d.key.startswith("debug.")]
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed")
    done = subprocess.run(
        ["systemd-analyze", "verify", str(UNIT)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "autopilot.service" not in done.stderr, done.stderr  # no warning about our unit


class NotifyListener:
    """systemd's $NOTIFY_SOCKET: a unix datagram socket that learns each sender's pid."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        self.sock.bind(path)
        self.got: list[tuple[float, int, str]] = []  # (monotonic time, sender pid, text)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        size = socket.CMSG_SPACE(struct.calcsize("iII"))
        while not self._stop.is_set():
            if not select.select([self.sock], [], [], 0.05)[0]:
                continue
            data, anc, _, _ = self.sock.recvmsg(4096, size)
            pid = -1
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid = struct.unpack("iII", payload[: struct.calcsize("iII")])[0]
            with self._lock:
                self.got.append((time.monotonic(), pid, data.decode()))

    def from_pid(self, pid: int, text: str) -> list[float]:
        """Times of the messages containing ``text`` sent by ``pid`` (NotifyAccess=main)."""
        with self._lock:
            return [t for t, p, msg in self.got if p == pid and text in msg.split("\n")]

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


def record_runs(path: Path) -> list[list[dict[str, Any]]]:
    """The appended flight record split into runs (wall-clock t_s restarts at each start)."""
    runs: list[list[dict[str, Any]]] = []
    last = math.inf
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if row["t_s"] < last:
            runs.append([])
        runs[-1].append(row)
        last = row["t_s"]
    return runs


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(90)
def test_stalled_tick_stops_pings_process_lives_supervisor_restarts_control_resumes(
    tmp_path: Path, reliability
) -> None:
    unit = parse_unit(UNIT)["Service"]
    watchdog_s = seconds(unit["WatchdogSec"][0])
    restart_s = seconds(unit["RestartSec"][0])
    on_failure = unit["Restart"] == ["on-failure"]
    stall_after_s, run2_s = 4.0, 2.5
    scen = tmp_path / "hold.yaml"
    scen.write_text(
        "name: hold\nduration_s: 60.0\nnoise: true\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n"
    )
    cfg = tmp_path / "autopilot.yaml"
    cfg.write_text(f"target_depth_m: 5.0\ndebug: {{stall_tick_after_s: {stall_after_s}}}\n")
    record = tmp_path / "flight.jsonl"
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    env = {"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": str(int(watchdog_s * 1e6))}
    runs: list[dict[str, Any]] = []
    with children(tmp_path / "logs") as started:
        sitl_port = free_udp_port()
        proxy = UdpRelay(sitl_port)  # keeps what the service sent, each restart a new peer
        try:
            start(started, "sitl", sitl_argv(sitl_port, scen), tmp_path)
            svc_argv = service_argv(
                cfg, f"udpout:127.0.0.1:{proxy.port}", clock="wall", record_path=record
            )
            # ---- the supervisor: start, wait READY, watch the pings, kill, restart
            for attempt in range(2):
                child = start(started, f"autopilot-{attempt}", svc_argv, tmp_path, env)
                run: dict[str, Any] = {"t_start": time.monotonic(), "child": child}
                deadline = run["t_start"] + 30  # TimeoutStartSec
                while not notify.from_pid(child.pid, "READY=1") and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert notify.from_pid(child.pid, "READY=1"), child.output()[-3000:]
                run["t_ready"] = notify.from_pid(child.pid, "READY=1")[0]
                while True:
                    time.sleep(0.02)
                    now = time.monotonic()
                    pings = notify.from_pid(child.pid, "WATCHDOG=1")
                    last = max([run["t_ready"], *pings])
                    if now - last > watchdog_s:  # the watchdog fires
                        run["t_fired"], run["last_ping"] = now, last
                        run["alive_when_fired"] = child.poll() is None
                        child.signal(signal.SIGABRT)
                        run["code"] = child.wait(10)
                        break
                    if attempt == 1 and now - run["t_ready"] > run2_s:  # systemctl stop
                        child.signal(signal.SIGTERM)
                        run["code"] = child.wait(10)
                        break
                    assert child.poll() is None, child.output()[-3000:]
                run["t_end"] = time.monotonic()
                run["pings"] = len(notify.from_pid(child.pid, "WATCHDOG=1"))
                runs.append(run)
                if attempt == 0:
                    assert on_failure and run["code"] != 0  # Restart=on-failure applies
                    time.sleep(restart_s)
        finally:
            proxy.close()
            notify.close()
    first, second = runs
    log1 = first["child"].output()
    # 1. the stall: pings stopped while the process was alive and still sending heartbeats
    assert "tick stalled on purpose" in log1
    assert first["alive_when_fired"] and first["code"] == -signal.SIGABRT
    gap = first["t_fired"] - first["last_ping"]
    assert gap > watchdog_s  # fired because the pings stopped, not before
    stalled = (first["last_ping"] + 0.6, first["t_fired"])  # pings were 0.5 s apart
    heartbeats = [
        m for _, m in proxy.messages("HEARTBEAT", *stalled) if m.get_srcComponent() == 191
    ]
    commands = [
        m for _, m in proxy.messages("COMMAND_LONG", *stalled)
        if m.command == mavlink.MAV_CMD_DO_SET_SERVO
    ]  # fmt: skip
    assert len(heartbeats) >= 1 and commands == []  # alive, but no tick: no elevator command
    assert first["pings"] >= 4  # it pinged (every WatchdogSec/4) until the stall
    # 2. the restart: READY again, pings again, elevator commands again, under control
    assert second["code"] == 0 and second["pings"] >= 3
    resumed = [
        m for _, m in proxy.messages("COMMAND_LONG", second["t_ready"], second["t_end"])
        if m.command == mavlink.MAV_CMD_DO_SET_SERVO
    ]  # fmt: skip
    assert len(resumed) >= 20  # 20 Hz for ~2.5 s
    rec = record_runs(record)
    assert len(rec) == 2, [len(r) for r in rec]
    assert sum(r["mode"] == "control" for r in rec[1]) >= 20
    # what the first run commanded on the wire is all in its record (the status task kept
    # flushing during the stall): records lost = wire commands - rows
    wire1 = [
        m for _, m in proxy.messages("COMMAND_LONG", first["t_start"], first["t_end"])
        if m.command == mavlink.MAV_CMD_DO_SET_SERVO
    ]  # fmt: skip
    lost = max(0, len(wire1) - len(rec[0]))
    assert lost == 0, (len(wire1), len(rec[0]))
    out_of_limits = sum(commands_out_of_limits(run) for run in rec)
    assert out_of_limits == 0
    reliability.add(
        "watchdog: stalled tick -> restart",
        inputs_tried=len(wire1) + len(resumed),
        faults_injected=1,
        survived=True,
        commands_out_of_limits=out_of_limits,
        records_lost=lost,
        note=f"tick stalled: no ping for {gap:.2f}s (WatchdogSec {watchdog_s:g}s) -> SIGABRT, "
        f"process alive ({len(heartbeats)} heartbeats meanwhile); restarted after "
        f"{restart_s:g}s, pings and {len(resumed)} commands resumed",
    )
