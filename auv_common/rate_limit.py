"""A token bucket, for wherever a storm of input could become a storm of output.

Shared: the service limits its log lines, STATUSTEXT, message-rate requests and MAVFTP
answers with it, and the simulator's MAVFTP server (the same :mod:`auv_common.ftp`) too.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class RateLimit:
    """A token bucket: at most ``rate_hz`` events a second on average, bursts of ``burst``.

    The one rate limiter of the service (storms must not be amplified): log lines
    per kind (:class:`autopilot.logs.LimitedLogger`), STATUSTEXT per sender
    (:mod:`autopilot.gcs`), ``SET_MESSAGE_INTERVAL`` batches (:mod:`autopilot.service`) and
    MAVFTP requests per sender (:mod:`auv_common.ftp`, also the simulator's) all use it. ``now`` is
    injectable for tests. :attr:`suppressed` counts the events refused since the last
    :meth:`take_suppressed`.
    """

    def __init__(
        self, rate_hz: float, burst: float, now: Callable[[], float] = time.monotonic
    ) -> None:
        if rate_hz <= 0 or burst < 1:
            raise ValueError(f"rate limit needs rate_hz > 0 and burst >= 1, got {rate_hz}, {burst}")
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self._now = now
        self._tokens = float(burst)
        self._t = now()
        self.suppressed = 0

    def _refill(self) -> None:
        now = self._now()
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_hz)
        self._t = now

    def ready(self) -> bool:
        """Whether :meth:`allow` would pass now (uses nothing up)."""
        self._refill()
        return self._tokens >= 1.0

    def allow(self) -> bool:
        """Use one token if there is one; otherwise count the event as suppressed."""
        self._refill()
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.suppressed += 1
        return False

    def take_suppressed(self) -> int:
        """The suppressed count since the last call (and reset it)."""
        n, self.suppressed = self.suppressed, 0
        return n
