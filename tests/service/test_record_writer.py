"""The flight-record writer: the tick never waits for the disk, rotation keeps every tick,
the size budget and the fsync interval hold (autopilot.record).

The disk is stalled in-process by patching ``os.fsync`` / ``os.write`` for the writer
thread only (a real stalled pipe in a real process is in tests/reliability).
"""

from __future__ import annotations

import errno
import itertools
import json
import os
import threading
import time

import pytest

from autopilot.record import FlightRecord
from auv_common.record import FIELDS, json_line, read, record_files, segment_path

ROW = {"t_s": 0.0, "depth_m": 5.0, "mode": "control", "controller": "asmc"}


def _writer_thread() -> bool:
    return threading.current_thread().name.startswith("flight-record")


def _row(i: int) -> dict[str, object]:
    return {**ROW, "t_s": round(i * 0.02, 6), "depth_m": 5.0 + i * 1e-3}


def _wait_for(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


class Stall:
    """A patched ``os.<name>`` that blocks whoever calls it until :meth:`release` (so a
    tick that did its own I/O would block too, and the timing below would catch it)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, name: str) -> None:
        self.real = getattr(os, name)
        self.entered = threading.Event()
        self.released = threading.Event()
        self.calls = 0
        monkeypatch.setattr(os, name, self)

    def __call__(self, *args: object) -> object:
        self.calls += 1
        self.entered.set()
        self.released.wait(30.0)
        return self.real(*args)

    def release(self) -> None:
        self.released.set()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("stalled", ["fsync", "write"])
def test_the_tick_never_waits_for_a_stalled_disk(tmp_path, monkeypatch, stalled) -> None:
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, sync_s=0.05)  # opened (and synced) at start
    stall = Stall(monkeypatch, stalled)
    rec.write(_row(0))
    assert stall.entered.wait(10.0), "the writer never reached the disk"
    # the writer thread is now blocked inside os.<stalled> until released: a write() that
    # waited for the disk would hang here (the test's timeout), so 1000 of them returning
    # while it is still held is the behaviour: the tick never waits for the disk
    for i in range(1, 1001):
        rec.write(_row(i))
    assert not stall.released.is_set() and rec.backlog > 0
    stall.release()
    rec.close()
    rows = read(path)
    assert [r["t_s"] for r in rows] == [_row(i)["t_s"] for i in range(1001)]


@pytest.mark.timeout(60)
def test_a_burst_of_rows_is_written_before_flush_s(tmp_path) -> None:
    """16 kB queued wake the writer early (a lockstep run makes rows far faster than 20 Hz;
    a full disk is then seen within a fraction of a second, as with a buffered file)."""
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=600.0)  # no periodic flush within the test
    for i in range(300):  # ~36 kB
        rec.write(_row(i))
    # on disk long before the 600 s flush: only the 16 kB wake-up can have written it
    assert _wait_for(lambda: path.stat().st_size > 16_000, 30.0)
    rec.close()
    assert len(read(path)) == 300


@pytest.mark.timeout(60)
def test_rotation_keeps_every_tick_in_order_within_the_budget(tmp_path) -> None:
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, max_mb=0.02, keep=1000)
    n = 3000
    for i in range(n):
        rec.write(_row(i))
        if i % 500 == 0:
            time.sleep(0.06)  # let rotations happen while rows keep coming
    rec.close()
    files = record_files(path)
    assert files[0] == path and files[1] == segment_path(path, 1)
    assert len(files) == rec.rotations + 1 >= 10
    for f in files:
        assert f.stat().st_size <= 20_000, f
        for line in f.read_text().splitlines():  # every file holds whole rows only
            json.loads(line)
    t = [r["t_s"] for r in read(path)]
    assert t == [_row(i)["t_s"] for i in range(n)]  # gapless, no tick twice


@pytest.mark.timeout(60)
def test_keep_deletes_the_oldest_files_and_a_restart_goes_on_in_the_last(tmp_path) -> None:
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, max_mb=0.01, keep=3)
    # about 40 files' worth, ending half-way through one (room left for the restart's row):
    # the rows differ in length, so the end is found by filling 10 kB files as the writer does
    files_done, used, n = 0, 0, 0
    while files_done < 40 or used < 5_000:
        size = len(json_line(_row(n))) + 1
        if used + size > 10_000:
            files_done, used = files_done + 1, 0
        used, n = used + size, n + 1
    for i in range(n):
        rec.write(_row(i))
    rec.close()
    files = record_files(path)
    assert len(files) == 3 and path not in files  # the first file went over the budget
    t = [r["t_s"] for r in read(path)]
    assert t == [_row(i)["t_s"] for i in range(n - len(t), n)]  # the newest, gapless
    last = files[-1]
    size = last.stat().st_size
    rec = FlightRecord(str(path), flush_s=0.05, max_mb=0.01, keep=3)  # same path again
    rec.write(_row(n))
    rec.close()
    assert record_files(path)[-1] == last and last.stat().st_size > size
    assert read(path)[-1]["t_s"] == _row(n)["t_s"]


@pytest.mark.timeout(60)
def test_rows_are_synced_at_the_interval_and_on_close(tmp_path, monkeypatch) -> None:
    synced: list[tuple[float, int]] = []  # (time, bytes on disk after the fsync)
    real = os.fsync

    def fsync(fd: int) -> None:
        real(fd)
        if _writer_thread():
            synced.append((time.monotonic(), os.fstat(fd).st_size))

    monkeypatch.setattr(os, "fsync", fsync)
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, sync_s=0.2)
    written: list[tuple[float, int]] = []  # (time queued, rows queued so far)
    t_end = time.monotonic() + 1.5
    i = 0
    while time.monotonic() < t_end:
        rec.write(_row(i))
        i += 1
        written.append((time.monotonic(), i))
        time.sleep(0.01)
    rec.close()
    # bytes of the first k rows, from the file itself
    ends = []
    offset = 0
    for line in path.read_bytes().splitlines(keepends=True):
        offset += len(line)
        ends.append(offset)
    assert len(ends) == i and synced[-1][1] == ends[-1]  # everything synced on close
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(synced)]
    assert 4 <= len(synced) <= 30, synced  # every ~0.2 s over 1.5 s, not every flush
    # the power-loss bound: each row was on disk within flush_s + sync_s (+ slack for a
    # loaded machine) of its write() call
    late = []
    for t_queued, k in written[:-1]:
        t_synced = next(t for t, b in synced if b >= ends[k - 1])
        late.append(t_synced - t_queued)
    assert max(late) < 0.05 + 0.2 + 0.5, (max(late), gaps)


@pytest.mark.timeout(60)
def test_a_full_backlog_drops_and_says_so_and_writer_errors_reach_the_tick(
    tmp_path, monkeypatch
) -> None:
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, backlog_mb=0.01)  # 10 kB
    stall = Stall(monkeypatch, "write")
    rec.write(_row(0))
    assert stall.entered.wait(10.0)
    with pytest.raises(OSError, match="backlog full") as info:
        for i in range(1, 1000):
            rec.write(_row(i))
    assert info.value.errno == errno.ENOBUFS and rec.dropped == 1
    stall.release()
    rec.close()
    assert len(read(path)) == rec.rows < 1000

    # a disk that refuses the bytes (ENOSPC): the next write() raises it, control goes on
    full = FlightRecord("/dev/full", flush_s=0.05)
    raised: list[OSError] = []

    def tick() -> bool:
        try:
            full.write(_row(0))
        except OSError as exc:
            raised.append(exc)
        return bool(raised)

    assert _wait_for(tick), "ENOSPC never reported"
    assert raised[0].errno == errno.ENOSPC and "flight record writer" in str(raised[0])
    with pytest.raises(OSError, match="not written"):
        full.close()


@pytest.mark.timeout(60)
def test_a_next_file_that_cannot_be_opened_loses_nothing(tmp_path) -> None:
    """Rotation into a name that cannot be opened (here a directory in the way): the error
    reaches the tick, the rows wait, and once the name is free they are all written."""
    path = tmp_path / "flight.jsonl"
    rec = FlightRecord(str(path), flush_s=0.05, max_mb=0.005)
    blocker = segment_path(path, 1)
    blocker.mkdir()
    raised: list[OSError] = []
    i = 0

    def tick() -> bool:
        nonlocal i
        try:
            rec.write(_row(i))
        except OSError as exc:
            raised.append(exc)
        i += 1
        time.sleep(0.001)
        return bool(raised)

    assert _wait_for(tick), "the failed rotation was never reported"
    assert raised[0].errno == errno.EISDIR, raised[0]
    blocker.rmdir()
    for _ in range(100):
        rec.write(_row(i))
        i += 1
    rec.close()
    assert [r["t_s"] for r in read(path)] == [_row(k)["t_s"] for k in range(i)]
    assert len(record_files(path)) >= 2


def test_the_size_budget_defaults_hold_a_day_at_50_hz(tmp_path) -> None:
    from autopilot.config import RecordConfig

    # a full row as the service writes it: every numeric field a full-precision float
    full = {k: -0.123456789012345678 * (i + 1) for i, k in enumerate(FIELDS)}
    full.update(controller="asmc", mode="failsafe", failsafe_reason="depth stale 0.52s>0.50s")
    full.update(fallback=False, missed=0, rejected=123, authority_health=2)
    full.update(authority_effectiveness=-0.1234, identifier_change="reengaged", input_event="")
    full.update(command_fate="contradicted")
    path = tmp_path / "one.jsonl"
    rec = FlightRecord(str(path))
    rec.write(full)
    rec.close()
    row_bytes = path.stat().st_size
    assert 450 < row_bytes < 890  # 870 B with every field (every float at full precision:
    # the worst case)
    cfg = RecordConfig()
    day_mb = row_bytes * 50 * 86400 / 1e6
    assert cfg.max_mb * cfg.keep >= day_mb, (cfg.max_mb, cfg.keep, day_mb)
    assert cfg.flush_s + cfg.sync_s <= 2.0  # the documented worst-case power-loss window
