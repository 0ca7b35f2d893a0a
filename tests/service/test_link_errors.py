"""Connection strings and transports that cannot work: the error names the part that is
wrong (the port out of range, the host that does not resolve, the address in use), and a
serial device that is not there yet at start is waited for, as after an unplug."""

from __future__ import annotations

import asyncio
import itertools
import os
import socket
import subprocess
import tty
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link import Link
from autopilot.serial_port import SerialPort
from auv_common.wire import parse_url
from auv_lab.processes import console_script

pytestmark = pytest.mark.timeout(60)

FRAME = bytes(
    mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mavlink.MAVLink(None, 1, 1))
)


@pytest.mark.parametrize(
    ("url", "says"),
    [
        ("udpout:127.0.0.1:99999", "port 99999 is outside 1..65535"),
        ("udpout:127.0.0.1:0", "port 0 is outside 1..65535"),
        ("udpin:0.0.0.0:70000", "port 70000 is outside 0..65535"),
        ("udpout:127.0.0.1:abc", "port 'abc' is not a number (expected udpout:HOST:PORT)"),
        ("udpout::14560", "no host to send to (expected udpout:HOST:PORT)"),
        ("tcp::5760", "no host to connect to (expected tcp:HOST:PORT)"),
        ("tcp:5760", "expected tcp:HOST:PORT"),
        ("/dev/ttyACM0,fast", "baud 'fast' is not a number"),
    ],
)
def test_a_bad_connection_string_names_the_wrong_part(url: str, says: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_url(url)
    assert str(err.value) == f"connection {url!r}: {says}"


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*console_script("autopilot"), "run", *args],
        cwd=cwd, capture_output=True, text=True, timeout=30,
    )  # fmt: skip


@pytest.mark.e2e
def test_autopilot_run_names_the_out_of_range_port_and_the_unknown_host(tmp_path: Path) -> None:
    done = _run("--connect", "udpout:127.0.0.1:99999", cwd=tmp_path)
    assert done.returncode == 1, done
    assert "port 99999 is outside 1..65535" in done.stderr, done.stderr
    done = _run("--connect", "udpout:nohost.invalid:14560", cwd=tmp_path)
    assert done.returncode == 1, done
    out = done.stdout + done.stderr
    assert "unknown host 'nohost.invalid'" in out and "Traceback" not in out, out
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        done = _run("--connect", f"udpin:127.0.0.1:{port}", cwd=tmp_path)
    out = done.stdout + done.stderr
    assert done.returncode == 1, out
    assert f"cannot listen on 127.0.0.1:{port} (Address already in use)" in out, out


class _Log:
    """What a SerialPort logs (event, fields), instead of its structlog logger."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Any:
        return lambda event, **kw: self.lines.append((level, event, kw))

    def events(self, event: str) -> list[dict[str, Any]]:
        return [kw for _, e, kw in self.lines if e == event]


def test_a_device_missing_at_start_is_waited_for_with_a_line_every_few_seconds(
    tmp_path: Path,
) -> None:
    """The flight controller's USB is not there when the service starts: no error, link
    down, a retry every reopen_s, a line every wait_log_s (loop time, so a busy machine
    cannot make the lines closer together); when the device appears it carries frames."""
    path = tmp_path / "ttyACM0"
    states: list[bool] = []
    got = bytearray()
    log = _Log()
    master = -1

    async def main() -> None:
        nonlocal master
        loop = asyncio.get_running_loop()
        port = SerialPort(str(path), 921600, loop, on_data=got.extend, on_state=states.append,
                          reopen_s=0.05, wait_log_s=0.3)  # fmt: skip
        port.log = log
        port.start()
        assert states == [False] and not port.is_open
        assert log.events("serial device missing at start, waiting for it")
        end = loop.time() + 20
        while len(log.events("still waiting for the serial device")) < 3 and loop.time() < end:
            await asyncio.sleep(0.05)
        waits = [kw["waited_s"] for kw in log.events("still waiting for the serial device")]
        assert len(waits) >= 3, log.lines
        assert all(b - a >= 0.3 - 0.1 for a, b in itertools.pairwise(waits)), waits
        assert port.stats["serial_reopen_failed"] >= len(waits)  # every line after a retry
        master, slave = os.openpty()
        tty.setraw(slave)
        path.symlink_to(os.ttyname(slave))  # plugged in
        os.close(slave)
        while not states[1:] and loop.time() < end:
            await asyncio.sleep(0.02)
        assert states == [False, True] and port.is_open
        os.write(master, FRAME)
        while len(got) < len(FRAME) and loop.time() < end:
            await asyncio.sleep(0.02)
        port.close()

    asyncio.run(main())
    os.close(master)
    assert bytes(got) == FRAME
    back = log.events("serial device back")
    assert len(back) == 1 and back[0]["after_s"] >= 0.9, back  # three wait lines, 0.3 s apart


def test_a_device_that_is_there_but_cannot_be_opened_is_an_error_at_once(tmp_path: Path) -> None:
    not_a_tty = tmp_path / "ttyUSB0"
    not_a_tty.write_text("a regular file where the device should be\n")

    async def main() -> None:
        link = Link(f"{not_a_tty},115200", on_message=lambda m, _t: None)
        with pytest.raises(OSError, match=f"cannot open serial device {not_a_tty}"):
            await link.open()
        link.close()

    asyncio.run(main())
