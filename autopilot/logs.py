"""Structured logging: JSON lines when stdout is not a terminal (journald), console otherwise.

Every event is one line with ``event``, ``level`` and an ISO timestamp plus its
key/value context, so ``journalctl -u autopilot -o cat | jq`` can filter it. Every logger
the service gets is a :class:`LimitedLogger` (a rate limit per kind of line), and
:class:`RateLimit` is the one token bucket the service uses wherever a storm of input
could become a storm of output (log lines, STATUSTEXT, message-rate requests).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import IO, Any

import structlog

LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING}
LEVELS["error"] = logging.ERROR
LOG_RATE_HZ = 1.0  # per kind of line, after the burst (LimitedLogger)
LOG_BURST = 10


def configure(level: str = "info", stream: IO[str] | None = None, json: bool | None = None) -> None:
    """Configure structlog once for the process (``json=None``: decide from the TTY)."""
    out = sys.stdout if stream is None else stream
    if json is None:
        json = not out.isatty()
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if json
        else structlog.dev.ConsoleRenderer(colors=out.isatty())
    )
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(LEVELS.get(level, logging.INFO)),
        logger_factory=structlog.PrintLoggerFactory(out),
        cache_logger_on_first_use=False,
    )


def get(name: str = "autopilot") -> LimitedLogger:
    """A logger carrying ``component=name``, rate-limited per kind of line."""
    return LimitedLogger(structlog.get_logger().bind(component=name))


class RateLimit:
    """A token bucket: at most ``rate_hz`` events a second on average, bursts of ``burst``.

    The one rate limiter of the service (storms must not be amplified): log lines
    per kind (:class:`LimitedLogger`), STATUSTEXT per sender (:mod:`autopilot.gcs`) and
    ``SET_MESSAGE_INTERVAL`` batches (:mod:`autopilot.service`) all use it. ``now`` is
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


class LimitedLogger:
    """A structlog logger with a rate limit per kind of line (the event text).

    Each kind gets ``burst`` lines at once and then ``rate_hz`` a second; the lines beyond
    are dropped and counted, and the next line of that kind that passes carries
    ``suppressed=N`` (or :meth:`flush` writes one ``log lines suppressed`` line per kind
    with its count). So a flood of one request can never turn into a flood of log lines
    (unlimited, 10k PARAM_SET/s would write 70,520 lines in 20 s), and nothing is lost
    silently. Errors use the same limit: an error repeated a thousand times a second is
    one line a second with its count.
    """

    def __init__(
        self,
        log: Any,
        rate_hz: float = LOG_RATE_HZ,
        burst: float = LOG_BURST,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self._log = log
        self._rate = (rate_hz, burst)
        self._now = now
        self._limits: dict[str, RateLimit] = {}

    def _emit(self, level: str, event: str, kw: dict[str, Any]) -> None:
        limit = self._limits.get(event)
        if limit is None:
            limit = self._limits[event] = RateLimit(*self._rate, now=self._now)
        if not limit.allow():
            return
        n = limit.take_suppressed()
        if n:
            kw["suppressed"] = n
        getattr(self._log, level)(event, **kw)

    def debug(self, event: str, **kw: Any) -> None:
        self._emit("debug", event, kw)

    def info(self, event: str, **kw: Any) -> None:
        self._emit("info", event, kw)

    def warning(self, event: str, **kw: Any) -> None:
        self._emit("warning", event, kw)

    def error(self, event: str, **kw: Any) -> None:
        self._emit("error", event, kw)

    def flush(self) -> None:
        """One line per kind with lines suppressed since its last line (and their count)."""
        for event, limit in self._limits.items():
            n = limit.take_suppressed()
            if n:
                self._log.warning("log lines suppressed", kind=event, suppressed=n)
