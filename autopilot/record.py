"""The per-tick flight record: one JSON object per line, NaN and infinities as ``null``.

The fields and their order are contracts section 5 (``auv_common.record.FIELDS``), each
explained in docs/service.md "Flight record". The tick never touches the disk:
:meth:`FlightRecord.write` encodes the row and queues its bytes; a writer thread hands the
queue to the OS every ``flush_s`` (or at 16 kB) and fsyncs every ``sync_s``, so a slow SD
card delays the record, never the tick, and a crash or a power cut loses a bounded tail.
Rows beyond ``backlog_mb`` are dropped, each raised from ``write``. A file grows to at most
``max_mb`` and the set rotates between two rows (at most ``keep`` files), so the set read
in order is gapless; a restart goes on in the last file after truncating a row cut short
(:attr:`FlightRecord.cut_bytes`). The figures are in docs/service.md "Writing, syncing and
rotating".
"""

from __future__ import annotations

import errno
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any

from auv_common.record import FIELDS, json_line, record_files, segment_index, segment_path
from auv_common.settings import param

MB = 1_000_000
CHUNK_MAX_BYTES = 256 * 1024  # one write() at most: a long backlog drains in steps
WAKE_BYTES = 16 * 1024  # this much queued wakes the writer before flush_s (fast lockstep runs)
CLOSE_TIMEOUT_S = 5.0  # close() waits this long for a stalled disk, then gives up
_FIELD_SET = frozenset(FIELDS)


@dataclass(frozen=True)
class RecordConfig:
    """Per-tick flight record and optional raw traffic log."""

    path: str | None = param(
        None, doc="JSON Lines flight record file (none = no record); {start} = UTC start time"
    )
    tlog: str | None = param(
        None, doc=".tlog of all MAVLink traffic (mavlogdump.py reads it); {start} as for path"
    )
    flush_s: float = param(
        1.0,
        lo=0.05,
        hi=1.0,
        unit="s",
        doc="the writer thread hands the queued rows to the OS at least this often (what a "
        "crash of the process can lose)",
    )
    sync_s: float = param(
        1.0,
        lo=0.05,
        hi=60.0,
        unit="s",
        doc="fsync at least this often, off the tick (a power cut loses at most about "
        "flush_s + sync_s of rows); longer spares an SD card's writes",
    )
    max_mb: float = param(
        128.0,
        lo=1.0,
        hi=1_000_000.0,
        unit="MB",
        doc="size budget of one record file: beyond it the writer goes on in the next file "
        "of the set (STEM.0001.SUFFIX, ...), never splitting a row",
    )
    keep: int = param(
        30,
        lo=1,
        hi=100_000,
        doc="files of the set kept, the one being written included; the oldest beyond are "
        "deleted (30 x 128 MB = 3.8 GB: a day at 50 Hz, at most ~870 B a row, is 3.76 GB)",
    )
    backlog_mb: float = param(
        32.0,
        lo=1.0,
        hi=4096.0,
        unit="MB",
        doc="rows queued in memory while the disk is slow or stalled (32 MB: ~19 min at "
        "50 Hz); beyond it new rows are dropped and counted (record_error)",
    )


def expand_path(path: str | None) -> str | None:
    """``{start}`` in a record/tlog path becomes the UTC start time (one file per run)."""
    if path is None:
        return None
    return path.replace("{start}", time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()))


def open_record(cfg: RecordConfig) -> tuple[FlightRecord | None, str]:
    """The ``record:`` section's flight record (None: none configured, or it cannot be
    opened) and why it could not be opened ("" = it was): an unwritable path flies
    without a record, and the service says so."""
    path = expand_path(cfg.path)
    if not path:
        return None, ""
    try:
        return FlightRecord.from_config(path, cfg), ""
    except OSError as exc:
        return None, f"{path}: {exc.strerror or exc}"


class FlightRecord:
    """Append-only JSON Lines writer: queued by the tick, written and synced by a thread."""

    def __init__(
        self,
        path: str,
        flush_s: float = 1.0,
        sync_s: float = 1.0,
        max_mb: float = 128.0,
        keep: int = 28,
        backlog_mb: float = 32.0,
    ) -> None:
        self.path = path
        self.flush_s = flush_s
        self.sync_s = sync_s
        self.max_bytes = int(max_mb * MB)
        self.keep = keep
        self.backlog_bytes = int(backlog_mb * MB)
        self.rows = 0  # rows accepted by write()
        self.dropped = 0  # rows refused because the backlog was full
        self.rotations = 0
        self.syncs = 0
        self.errors = 0  # failed writes/syncs/rotations in the writer thread
        self._lock = threading.Lock()
        self._queue: list[bytes] = []  # filled by the tick, taken by the writer
        self._queue_bytes = 0  # bytes in _queue (what a wake-up would take)
        self._queued_bytes = 0  # queued or taken but not yet written (the backlog)
        self._reported_errors = 0
        self._last_error: OSError | None = None
        self._todo: deque[bytes] = deque()  # writer-owned: rows taken, not yet fully written
        self._offset = 0  # bytes of _todo[0:] already written to the current file
        self._dirty = False  # written since the last fsync
        self._syncable = True  # False for a pipe or device (fsync: EINVAL)
        self.cut_bytes = 0  # bytes of a cut last row removed when the file was opened
        # Opened here, before the tick starts: an unwritable path is an error now.
        existing = record_files(path)  # a restart with the same path goes on in its last file
        self._index = (segment_index(path, existing[-1]) or 0) if existing else 0
        self._fd = -1
        self._size = 0
        self._open(segment_path(path, self._index))
        self._wake = threading.Event()  # set by the tick (WAKE_BYTES queued) and by close()
        self._closing = False
        self._thread = threading.Thread(
            target=self._run, name=f"flight-record {Path(path).name}", daemon=True
        )
        self._thread.start()

    @classmethod
    def from_config(cls, path: str, cfg: RecordConfig) -> FlightRecord:
        """A writer at ``path`` with the ``record:`` section's flush, sync and size budget."""
        return cls(path, cfg.flush_s, cfg.sync_s, cfg.max_mb, cfg.keep, cfg.backlog_mb)

    # ------------------------------------------------------------ tick side
    def write(self, row: dict[str, Any]) -> None:
        """Queue one tick (never waits for the disk); unknown keys are an error.

        Raises OSError after queueing when the writer thread failed since the last call
        (disk full, file gone) or when the backlog is full and this row was dropped.
        """
        if tuple(row) != FIELDS:  # the service's rows are complete and in order: no copy
            if not _FIELD_SET.issuperset(row):
                raise KeyError(f"not flight-record fields: {sorted(set(row) - _FIELD_SET)}")
            row = {k: row.get(k) for k in FIELDS}
        line = (json_line(row) + "\n").encode()
        with self._lock:
            full = self._queued_bytes + len(line) > self.backlog_bytes
            if not full:
                self._queue.append(line)
                self._queued_bytes += len(line)
                self._queue_bytes += len(line)
            wake = self._queue_bytes >= WAKE_BYTES
            new_error = self.errors != self._reported_errors
            self._reported_errors = self.errors
            error = self._last_error
        if wake:
            self._wake.set()  # a flag and a notify, no I/O
        if full:
            self.dropped += 1
            raise OSError(
                errno.ENOBUFS,
                f"flight record backlog full ({self.backlog_bytes / MB:g} MB, disk not "
                f"taking rows): row dropped ({self.dropped} so far)",
            )
        self.rows += 1
        if new_error and error is not None:
            raise OSError(error.errno, f"flight record writer: {error.strerror or error}")

    @property
    def backlog(self) -> int:
        """Bytes queued and not yet written to the OS."""
        with self._lock:
            return self._queued_bytes

    def close(self) -> None:
        """Write and fsync everything queued, then close (waits at most CLOSE_TIMEOUT_S).

        Raises OSError when the last rows could not be written (a stalled or failing disk).
        """
        if self._closing:
            return
        self._closing = True
        self._wake.set()
        self._thread.join(CLOSE_TIMEOUT_S)
        if self._thread.is_alive():
            raise OSError(
                errno.ETIMEDOUT,
                f"flight record: disk still stalled after {CLOSE_TIMEOUT_S:g} s, "
                f"{self.backlog} bytes not written",
            )
        if self._last_error is not None and self.backlog:
            raise OSError(
                self._last_error.errno,
                f"flight record: {self.backlog} bytes not written: {self._last_error}",
            )

    # ---------------------------------------------------------- writer side
    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        last_sync = time.monotonic()
        while True:
            if self._wake.wait(max(0.0, next_flush - time.monotonic())):
                self._wake.clear()  # early: WAKE_BYTES queued, or close()
            else:
                next_flush = max(next_flush + self.flush_s, time.monotonic())
            closing = self._closing
            with self._lock:
                taken, self._queue, self._queue_bytes = self._queue, [], 0
            self._todo.extend(taken)
            try:
                self._write_todo()
                # sync_s is counted in whole flush periods: half a period of tolerance
                due = time.monotonic() - last_sync >= self.sync_s - self.flush_s / 2
                if self._dirty and (due or closing):
                    self._sync()
                    last_sync = time.monotonic()
            except Exception as exc:  # kept: the rows are retried on the next period
                error = exc if isinstance(exc, OSError) else OSError(errno.EIO, repr(exc))
                with self._lock:
                    self.errors += 1
                    self._last_error = error
            if closing:
                if self._fd >= 0:
                    os.close(self._fd)
                    self._fd = -1
                return

    def _write_todo(self) -> None:
        """Write every taken row, rotating between rows; on OSError what is left stays."""
        while self._todo:
            if self._fd < 0:  # the next file could not be opened last time: try again
                self._rotate()
                continue
            base = self._size - self._offset  # the file's size before _todo[0]
            room = self.max_bytes - base
            n, size = 0, 0
            for line in self._todo:
                if (size + len(line) > room and base + size > 0) or (
                    n and size + len(line) > CHUNK_MAX_BYTES
                ):
                    break
                n, size = n + 1, size + len(line)
            if n == 0:  # the next row does not fit in the current file
                self._rotate()
                continue
            chunk = memoryview(b"".join(islice(self._todo, n)))[self._offset :]
            while chunk:
                k = os.write(self._fd, chunk)
                self._offset += k
                self._size += k
                self._dirty = True
                chunk = chunk[k:]
            done = 0
            for _ in range(n):
                done += len(self._todo.popleft())
            self._offset = 0
            with self._lock:
                self._queued_bytes -= done

    def _cut_tail(self) -> int:
        """Truncate the open file after its last complete row (a row cut by a crash, a
        power cut or a full disk); the bytes removed."""
        size, end = self._size, self._size
        while end > 0:
            start = max(0, end - 4096)
            block = os.pread(self._fd, end - start, start)
            i = block.rfind(b"\n")
            if i >= 0:
                end = start + i + 1
                break
            end = start
        if end < size:
            os.ftruncate(self._fd, end)
            self._size = end
        return size - end

    def _sync(self) -> None:
        if self._syncable and self._fd >= 0:
            try:
                os.fsync(self._fd)
            except OSError as exc:
                if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EROFS):
                    raise
                self._syncable = False  # a pipe or a device: nothing to sync
        self.syncs += 1
        self._dirty = False

    def _rotate(self) -> None:
        """Close the full file (synced first), open the next, delete the oldest beyond keep."""
        if self._fd >= 0:
            self._sync()
            os.close(self._fd)
            self._fd = -1
            self._index += 1
            self.rotations += 1
        self._open(segment_path(self.path, self._index))
        files = record_files(self.path)
        for old in files[: max(0, len(files) - self.keep)]:
            old.unlink(missing_ok=True)

    def _open(self, path: Path) -> None:
        created = not path.exists()
        self._fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o666)
        self._size = os.fstat(self._fd).st_size
        self._offset = 0
        if self._size:  # a restart on the same path: never append to a row cut short
            self.cut_bytes += self._cut_tail()
        if created:  # the new name must survive a power cut too
            try:
                dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
            except OSError:
                return
            try:
                os.fsync(dir_fd)
            except OSError:
                pass
            finally:
                os.close(dir_fd)
