"""The service's serial transport on a real pty (autopilot/serial_port.py via Link): frames
split across reads, garbage between frames, and a device that goes away and comes back
under the same (symlinked) name."""

from __future__ import annotations

import asyncio
import os
import random
import tty
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link import Link

pytestmark = pytest.mark.timeout(30)


def _pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def _frames(n: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, 1, 1)
    out = []
    for i in range(n):
        msg = mavlink.MAVLink_named_value_float_message(i, b"n", float(i))
        out.append(msg.pack(mav))
    return out


async def _collect(link: Link, got: list[Any], n: int, timeout_s: float) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while len(got) < n and loop.time() < end:
        await asyncio.sleep(0.01)


def test_frames_split_at_every_boundary_and_garbage_between_them_all_arrive(
    tmp_path: Path,
) -> None:
    master, slave, device = _pty()
    frames = _frames(200)
    rng = random.Random(7)
    stream = bytearray()
    for f in frames:
        stream += f
        if rng.random() < 0.5:  # line noise between frames (no MAVLink start byte in it)
            stream += bytes(rng.choice(range(0x00, 0xFD)) for _ in range(rng.randint(1, 9)))
    got: list[Any] = []

    async def main() -> None:
        link = Link(f"{device},921600", on_message=lambda m, _t: got.append(m))
        await link.open()
        try:
            i = 0
            while i < len(stream):  # writes of 1..40 bytes: frames cut anywhere
                step = rng.randint(1, 40)
                os.write(master, bytes(stream[i : i + step]))
                i += step
                await asyncio.sleep(0)
            await _collect(link, got, len(frames), 5.0)
        finally:
            link.close()

    asyncio.run(main())
    os.close(master)
    os.close(slave)
    values = [m.value for m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert values == [float(i) for i in range(200)]  # every frame, in order, none invented


def test_device_gone_is_one_event_no_busy_loop_and_it_is_reopened_by_its_path(
    tmp_path: Path,
) -> None:
    link_path = tmp_path / "ttyACM0"
    master, slave, device = _pty()
    link_path.symlink_to(device)
    os.close(slave)  # only the service holds the device end now
    states: list[bool] = []
    got: list[Any] = []
    frame = _frames(1)[0]
    cpu: dict[str, float] = {}

    async def main() -> None:
        nonlocal master
        link = Link(f"{link_path},921600", on_message=lambda m, _t: got.append(m))
        link.on_transport = states.append
        await link.open()
        try:
            os.write(master, frame)
            await _collect(link, got, 1, 3.0)
            assert len(got) == 1
            os.close(master)  # unplugged: the pty's other end is gone ...
            master = -1
            # ... and so is its name, as udev removes /dev/serial/by-id links (the pty's
            # number is free again: another process's new pty may take it)
            link_path.unlink()
            t0, c0 = os.times().elapsed, sum(os.times()[:2])
            await asyncio.sleep(3.0)  # gone for 3 s: the loop must stay idle
            cpu["share"] = (sum(os.times()[:2]) - c0) / (os.times().elapsed - t0)
            assert states == [False] and not link.transport_up
            link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))  # dropped, counted
            # a new adapter appears under the same name
            master, slave2, device2 = _pty()
            link_path.symlink_to(device2)
            os.close(slave2)
            end = asyncio.get_running_loop().time() + 10.0  # the next reopen (every 1 s)
            while len(states) < 2 and asyncio.get_running_loop().time() < end:
                await asyncio.sleep(0.05)
            assert states == [False, True] and link.transport_up
            os.write(master, frame)
            await _collect(link, got, 2, 3.0)
            assert len(got) == 2
            link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            await asyncio.sleep(0.1)
            data = os.read(master, 1024)  # the new device carries our messages again
            assert data[:1] == bytes([mavlink.PROTOCOL_MARKER_V2])
        finally:
            link.close()
            if master >= 0:
                os.close(master)

    asyncio.run(main())
    assert cpu["share"] < 0.03, cpu  # a few % of a core at most (a busy loop takes ~97 %)
    print(f"CPU share while the device was gone: {cpu['share'] * 100:.2f} % of a core")
