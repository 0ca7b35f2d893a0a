"""auv-sitl --listen serial:pty: the device it prints carries MAVLink both ways as a byte
stream (frames split anywhere, garbage between them), and --pty-link names it."""

from __future__ import annotations

import os
import re
import select
import signal
import termios
import time
import tty
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_lab.processes import children, console_script, start, wait_for
from tests.support.sitl_harness import final_stats, output

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(30)]


def test_pty_serves_the_vehicle_with_split_frames_and_garbage(tmp_path: Path) -> None:
    link = tmp_path / "ttyFC"
    with children(tmp_path / "logs") as kids:
        argv = [*console_script("auv-sitl"), "--listen", "serial:pty", "--pty-link", str(link)]
        sitl = start(kids, "sitl", argv, tmp_path / "logs")
        assert wait_for(lambda: "auv-sitl: serial pty /dev/pts/" in output(sitl), 10)
        device = re.search(r"serial pty (/dev/pts/\d+)", output(sitl)).group(1)  # type: ignore[union-attr]
        assert os.path.realpath(link) == device
        fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            mav = mavlink.MAVLink(None, 1, 191)
            hb = mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav)
            req = mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1).pack(mav)
            stream = b"\x00\x11garbage" + hb + b"\x42" * 5 + req
            for i in range(0, len(stream), 3):  # 3-byte writes: every frame split
                os.write(fd, stream[i : i + 3])
                time.sleep(0.001)
            parser = mavlink.MAVLink(None, 1, 191)
            parser.robust_parsing = True
            got: list[str] = []
            end = time.monotonic() + 5.0
            while "PARAM_VALUE" not in got and time.monotonic() < end:
                if select.select([fd], [], [], 0.2)[0]:
                    for m in parser.parse_buffer(os.read(fd, 4096)) or []:
                        got.append(m.get_type())
            assert "PARAM_VALUE" in got and "HEARTBEAT" in got, got
        finally:
            termios.tcflush(fd, termios.TCIOFLUSH)
            os.close(fd)
        sitl.signal(signal.SIGTERM)
        assert sitl.wait(10) == 0
    stats = final_stats(sitl)
    assert stats["param_requests"] == 1 and stats["rx_bad_data"] + stats["rx_bad_prefix"] > 0
    assert not link.exists() and not link.is_symlink()  # the symlink is removed at exit
