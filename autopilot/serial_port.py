"""The serial transport of the MAVLink link: a device path, opened, read and reopened.

A USB serial adapter to the flight controller can go away (unplugged, a brown-out) and come
back under the same name; this module makes that an event, not a failure mode. Reads are
driven by ``loop.add_reader`` (nothing polls); a read error or a hang-up closes the device,
logs one line, calls ``on_state(False)`` and stops watching it; the same path (a symlink
followed anew) is retried every ``reopen_s``, and a device missing at start is waited for
the same way instead of exiting. Writes never block: what the port cannot take waits in a
bounded buffer (``TX_MAX``); one that has not drained within ``stall_s`` makes the port
:attr:`SerialPort.blocked` and further writes are refused until it drains, so no caller
reports a frame as sent that only waits. The owner (:class:`autopilot.link.Link`)
reassembles frames split across reads. docs/usage.md and docs/service.md give the log lines.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from autopilot import logs

TX_MAX = 16384  # bytes queued for a slow serial port before frames are dropped
REOPEN_S = 1.0  # how often a gone device is looked for again
WAIT_LOG_S = 5.0  # how often "still waiting" is logged while it is gone
READ_MAX = 4096
STALL_S = 1.0  # a write buffer not emptied this long: the port is blocked


class SerialPort:
    """One serial device path on an asyncio loop, reopened by its path after it goes away."""

    def __init__(
        self,
        path: str,
        baud: int,
        loop: asyncio.AbstractEventLoop,
        on_data: Callable[[bytes], Any],
        on_state: Callable[[bool], None] | None = None,
        stats: Counter[str] | None = None,
        reopen_s: float = REOPEN_S,
        stall_s: float = STALL_S,
        clock: Callable[[], float] = time.monotonic,
        wait_log_s: float = WAIT_LOG_S,
    ) -> None:
        self.path = path
        self.baud = baud
        self._loop = loop
        self._on_data = on_data
        self._on_state = on_state
        self.stats: Counter[str] = stats if stats is not None else Counter()
        self.reopen_s = reopen_s
        self.stall_s = stall_s
        self._clock = clock
        self._tx_since: float | None = None  # when the write buffer last became non-empty
        self._blocked = False
        self.wait_log_s = wait_log_s
        self._gone_since = 0.0  # loop time the device went (or was missing at start)
        self._last_wait_log = 0.0
        self._serial: Any = None
        self._fd: int | None = None
        self._tx = bytearray()
        self._closed = False
        self._reopen: asyncio.TimerHandle | None = None
        self.log = logs.get("serial")

    @property
    def blocked(self) -> str:
        """Why nothing we write leaves now ("" when it does): the write buffer has not
        emptied for ``stall_s``."""
        since = self._tx_since
        if since is None or not self._tx:
            return ""
        waited = self._clock() - since
        if waited < self.stall_s:
            return ""
        if not self._blocked:
            self._blocked = True
            self.stats["tx_stalled"] += 1
            self.log.warning(
                "serial write blocked", device=self.path, queued=len(self._tx), waited_s=waited
            )
        return f"serial: {self.path} not draining ({len(self._tx)} bytes for {waited:.1f}s)"

    @property
    def is_open(self) -> bool:
        """True while the device is open (False while it is gone)."""
        return self._serial is not None

    def open(self) -> None:
        """Open the device now; raises OSError (pyserial's SerialException) if it cannot."""
        import serial  # pyserial, a runtime dependency

        try:
            port = serial.Serial(self.path, self.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open serial device {self.path}: {exc}") from exc
        self._serial = port
        self._fd = port.fileno()
        self._loop.add_reader(self._fd, self._readable)

    def start(self) -> None:
        """Open the device, or wait for it when its path does not exist yet (as after an
        unplug: ``on_state(False)``, a retry every ``reopen_s``). A path that exists but
        cannot be opened raises OSError naming the device and why."""
        try:
            self.open()
        except OSError:
            if os.path.exists(self.path):  # there, but not usable: the operator must know
                raise
            self.stats["serial_missing_at_start"] += 1
            self._mark_gone()
            self.log.warning(
                "serial device missing at start, waiting for it",
                device=self.path,
                retry_every_s=self.reopen_s,
            )
            if self._on_state is not None:
                self._on_state(False)
            self._schedule_reopen()

    # ----------------------------------------------------------------- read
    def _readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, READ_MAX)
        except BlockingIOError:
            return
        except OSError as exc:  # EIO: the pty's other end closed; ENXIO/ENODEV: USB gone
            self._gone(exc.strerror or str(exc))
            return
        if not data:  # readable with nothing to read: hung up
            self._gone("end of file (hung up)")
            return
        self.stats["serial_rx_bytes"] += len(data)
        self._on_data(data)

    # ----------------------------------------------------------------- write
    def write(self, buf: bytes) -> bool:
        """Queue ``buf``; never blocks. False when it was dropped (a full buffer or a gone
        device, counted), so the caller never reports a frame as sent that was not."""
        if self._fd is None:
            self.stats["serial_tx_while_gone"] += 1
            return False
        if self._tx:
            if self.blocked:
                self.stats["tx_refused_blocked"] += 1
                return False
            if len(self._tx) + len(buf) > TX_MAX:
                self.stats["tx_overflow"] += 1
                return False
            self._tx += buf
            return True
        try:
            n = os.write(self._fd, buf)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._gone(exc.strerror or str(exc))
            return False
        if n < len(buf):
            self._tx += buf[n:]
            self._tx_since = self._clock()
            self._loop.add_writer(self._fd, self._flush)
        return True

    def _flush(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            n = os.write(fd, self._tx)
        except BlockingIOError:
            return
        except OSError as exc:
            self._gone(exc.strerror or str(exc))
            return
        del self._tx[:n]
        if not self._tx:
            self._loop.remove_writer(fd)
            self._tx_since = None
            if self._blocked:
                self._blocked = False
                self.log.info("serial write drained", device=self.path)

    # ----------------------------------------------------------------- gone / back
    def _release(self) -> None:
        fd, port = self._fd, self._serial
        self._fd = None
        self._serial = None
        self._tx.clear()
        self._tx_since, self._blocked = None, False
        if fd is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(fd)
            with contextlib.suppress(Exception):
                self._loop.remove_writer(fd)
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    def _mark_gone(self) -> None:
        self._gone_since = self._last_wait_log = self._loop.time()

    def _gone(self, why: str) -> None:
        self._release()
        self._mark_gone()
        self.stats["serial_gone"] += 1
        self.log.warning(
            "serial device gone", device=self.path, why=why, retry_every_s=self.reopen_s
        )
        if self._on_state is not None:
            self._on_state(False)
        self._schedule_reopen()

    def _schedule_reopen(self) -> None:
        if not self._closed:
            self._reopen = self._loop.call_later(self.reopen_s, self._try_reopen)

    def _try_reopen(self) -> None:
        self._reopen = None
        if self._closed:
            return
        try:
            self.open()
        except OSError as exc:
            self.stats["serial_reopen_failed"] += 1
            now = self._loop.time()
            if now - self._last_wait_log >= self.wait_log_s:
                self._last_wait_log = now
                self.log.warning(
                    "still waiting for the serial device",
                    device=self.path,
                    waited_s=round(now - self._gone_since, 1),
                    why=str(exc.__cause__ or exc),
                )
            self._schedule_reopen()
            return
        self.stats["serial_reopened"] += 1
        self.log.info(
            "serial device back",
            device=self.path,
            after_s=round(self._loop.time() - self._gone_since, 1),
        )
        if self._on_state is not None:
            self._on_state(True)

    def close(self) -> None:
        """Close the device and stop looking for it."""
        self._closed = True
        if self._reopen is not None:
            self._reopen.cancel()
            self._reopen = None
        self._release()
