"""The service against auv-sitl in real time (wall clocks on both sides), with systemd's
notify protocol watched by a fake NOTIFY_SOCKET listener. Short on purpose: real time on a
shared 2-core machine is noisy, so the margins below are honest, not tight."""

from __future__ import annotations

import math
import re
import socket
import threading

import pytest

pytestmark = pytest.mark.e2e


class NotifyListener:
    """A unix datagram socket standing in for systemd's $NOTIFY_SOCKET."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.2)
        self.got: list[str] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.got.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_realtime_dropout_goes_safe_and_resumes_with_sd_notify(loop, tools, tmp_path) -> None:
    scen = tools.scenario_file(
        loop.tmp,
        "name: rt-dropout\nduration_s: 9.0\nnoise: true\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\n"
        "events:\n"
        "  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}\n"
        "  - {time_s: 3.0, kind: sensor_dropout, sensor: all, duration_s: 1.5}\n",
    )
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    try:
        sitl = loop.sitl(scenario=scen, lockstep=False)
        svc = loop.service(
            clock="wall",
            config={"target_depth_m": 5.0, "failsafe": {"stale_s": 0.5}},
            env={"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": "1000000"},
        )
        assert tools.finish(sitl, svc, 40) == 0, svc.output()[-3000:]
    finally:
        notify.close()
    rows = loop.rows()
    # failsafe entered because the data went stale, at an age of at most stale + one tick
    # + that tick's own lateness (in the record: a busy machine wakes the tick late)
    first = next(r for r in rows if r["mode"] == "failsafe" and "stale" in r["failsafe_reason"])
    age = float(re.search(r"stale ([0-9.]+)s", first["failsafe_reason"]).group(1))
    # the reason prints the age with 2 decimals: 0.5003 s reads "0.50"
    assert 0.5 <= age <= 0.5 + 0.05 + first["lateness_s"] + 0.005, first
    # the last fresh data is the dropout's start (scenario 3.0 s) on the service's clock,
    # which starts with the SITL's first frame answered (start-up apart: 0.5 s margin)
    assert 2.5 < first["t_s"] - age < 3.5, first
    assert all(r["mode"] == "control" for r in rows if 1.0 < r["t_s"] < first["t_s"])
    safe = [r for r in rows if first["t_s"] <= r["t_s"] < first["t_s"] + 0.8]
    assert safe and all(r["mode"] == "failsafe" and r["elevator_cmd_rad"] == 0.0 for r in safe)
    back = [r for r in rows if 5.5 < r["t_s"] < 8.5]
    assert back and all(r["mode"] == "control" for r in back)
    assert max(abs(r["depth_m"] - 5.0) for r in back) < 1.0  # recovering (lockstep checks it)
    assert all(abs(r["elevator_cmd_rad"]) <= math.radians(20) + 1e-9 for r in rows)
    # systemd: READY once from the tick loop, then watchdog pings, then STOPPING
    assert notify.got and notify.got[0].startswith("READY=1")
    pings = notify.got.count("WATCHDOG=1")
    assert pings >= 10, notify.got[:5]
    assert notify.got[-1] == "STOPPING=1"
