"""systemd notification protocol without a dependency: one datagram to $NOTIFY_SOCKET.

``Type=notify`` units wait for ``READY=1``; with ``WatchdogSec=`` systemd kills and
(with ``Restart=on-failure``) restarts a service that stops sending ``WATCHDOG=1``.
The service sends both only from its tick loop, so a stalled tick stops them.
Without ``$NOTIFY_SOCKET`` (not under systemd) every call is a cheap no-op.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Mapping


class Notifier:
    """Sends sd_notify messages; rate-limits watchdog pings to a fraction of WatchdogSec."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        self._addr: str | None = None
        self._sock: socket.socket | None = None
        if addr:
            # A leading '@' names a Linux abstract socket.
            self._addr = "\0" + addr[1:] if addr.startswith("@") else addr
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        self.watchdog_s: float | None = None
        if usec.isdigit() and (not pid or pid == str(os.getpid())):
            self.watchdog_s = int(usec) / 1e6
        # Ping at least 4 times per watchdog period (once a second without one).
        self.ping_every_s = min(1.0, self.watchdog_s / 4) if self.watchdog_s else 1.0
        self._last_ping = -1e9
        self.ready_sent = False
        self.sent = 0
        self.errors = 0

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, state: str) -> bool:
        """Send ``state`` (e.g. ``"READY=1"``); False when not under systemd or on error."""
        if self._sock is None or self._addr is None:
            return False
        try:
            self._sock.sendto(state.encode("utf-8"), self._addr)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> None:
        """READY=1 (once)."""
        if not self.ready_sent:
            self.ready_sent = True
            self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self, now_s: float | None = None) -> None:
        """WATCHDOG=1, at most every ``ping_every_s``."""
        now = time.monotonic() if now_s is None else now_s
        if now - self._last_ping >= self.ping_every_s:
            self._last_ping = now
            self.notify("WATCHDOG=1")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
