"""A stalled disk never stalls the tick, in a real ``autopilot run``.

The flight record is a named pipe whose reader does not read: once the pipe's buffer
(64 kB, about 110 rows) is full, the writer thread's ``write()`` blocks in the kernel, as
on an SD card that stops taking data. The SITL runs in lockstep, so a tick that waited
for the record would leave a frame unanswered (``lockstep_timeouts``). Then the reader
drains the pipe and every tick must come out, in order.
"""

from __future__ import annotations

import fcntl
import itertools
import json
import os
import termios
import threading
import time

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""
PIPE_NEARLY_FULL_BYTES = 48 * 1024  # of the 64 kB buffer: the next writes block


@pytest.mark.timeout(120)
def test_ticks_go_on_while_the_record_cannot_be_written(rig, reliability) -> None:
    fifo = rig.tmp / "flight.jsonl"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # present, but reads nothing yet
    scen = rig.scenario(HOLD, duration=300.0, noise=False, name="hold")
    truth = rig.tmp / "truth.jsonl"
    sitl = rig.sitl(scen, truth=truth)
    svc = rig.service({"target_depth_m": 5.0}, record=fifo)
    # wait until the pipe is (nearly) full: from here on the record's write() blocks
    deadline = time.monotonic() + 60

    def queued() -> int:
        buf = bytearray(4)
        fcntl.ioctl(reader, termios.FIONREAD, buf)
        return int.from_bytes(buf, "little")

    while queued() < PIPE_NEARLY_FULL_BYTES and time.monotonic() < deadline:
        time.sleep(0.05)
    assert queued() >= PIPE_NEARLY_FULL_BYTES, svc.output()[-2000:]
    t_full = time.monotonic()
    assert sitl.wait(90) == 0, sitl.output()[-2000:]  # the whole flight, record stalled
    stalled_s = time.monotonic() - t_full
    assert stalled_s > 2.0, stalled_s  # the flight went on for seconds with write() blocked
    stats = rig.sitl_stats(sitl)
    # now the "disk" comes back: drain the pipe while the service writes its backlog
    data = bytearray()
    done = threading.Event()

    def drain() -> None:
        os.set_blocking(reader, True)
        while chunk := os.read(reader, 1 << 16):
            data.extend(chunk)
        done.set()

    thread = threading.Thread(target=drain, daemon=True)
    thread.start()
    code = rig.stop(svc)
    assert done.wait(30), "the record writer never closed the pipe"
    os.close(reader)
    counters = rig.service_counters(svc)
    rows = [json.loads(line) for line in bytes(data).decode().splitlines()]
    t = [r["t_s"] for r in rows]
    # lockstep ticks are one frame apart; after the SITL ended the service ticks on its
    # link timeout (safe position), so there only the order is checked
    flight = [r["t_s"] for r in rows if r["mode"] == "control"]
    gaps = [(a, b) for a, b in itertools.pairwise(flight) if abs(b - a - 0.05) > 1e-6]
    ticks = counters["ticks"]
    reliability.add(
        "durability: record disk stalled",
        inputs_tried=stats["frames"],
        faults_injected=1,
        survived=code == 0 and stats["lockstep_timeouts"] == 0,
        records_lost=ticks - len(rows),
        note=f"write() blocked {stalled_s:.1f} s; {len(rows)} of {ticks} rows once drained",
    )
    assert code == 0, svc.output()[-3000:]
    # the tick never waited: every lockstep frame answered with one command, none late
    assert stats["cmd_set_servo"] == stats["frames"] > 400, stats
    assert stats["lockstep_timeouts"] == 0, stats
    assert counters["service"].get("record_error", 0) == 0, counters
    # and nothing was lost once the disk took the data again: gapless, every tick
    assert len(rows) == ticks and len(flight) >= stats["frames"] - 5, (len(rows), ticks)
    assert not gaps and all(b > a for a, b in itertools.pairwise(t)), gaps[:5]
