"""Structured logging: JSON lines when stdout is not a terminal (journald), console otherwise.

Every event is one line with ``event``, ``level`` and an ISO timestamp plus its
key/value context, so ``journalctl -u autopilot -o cat | jq`` can filter it. Every logger
the service gets is a :class:`LimitedLogger` (a rate limit per kind of line), and
:class:`~auv_common.rate_limit.RateLimit` is the one token bucket the service uses wherever
a storm of input could become a storm of output (log lines, STATUSTEXT, message-rate
requests).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import IO, Any

import structlog

from auv_common.rate_limit import RateLimit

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


class Waiting:
    """Events over a :class:`RateLimit` that wait for it, in order, instead of being dropped:
    a burst of events is delayed, never lost to the budget. At most ``max_waiting`` wait;
    beyond, the least important (the highest ``level``, MAVLink severities: 0 EMERGENCY ..
    7 DEBUG; the oldest of them) is dropped, so only a storm of events loses any, and the
    least important first. Counted in ``stats``: ``NAME_delayed`` (events that waited),
    ``NAME_suppressed`` (dropped).
    """

    def __init__(self, limit: RateLimit, max_waiting: int, stats: Any, name: str) -> None:
        self.limit = limit
        self.max_waiting = max_waiting
        self.stats = stats
        self.name = name
        self.waiting: list[tuple[int, str]] = []

    def add(self, level: int, text: str) -> None:
        """One event; :meth:`due` hands it out when the budget allows."""
        if self.waiting or not self.limit.ready():
            self.stats[f"{self.name}_delayed"] += 1
        self.waiting.append((level, text))
        if len(self.waiting) > self.max_waiting:
            least = max(range(len(self.waiting)), key=lambda i: self.waiting[i][0])
            del self.waiting[least]
            self.stats[f"{self.name}_suppressed"] += 1

    def due(self, all_now: bool = False) -> list[tuple[int, str]]:
        """The events to send now, oldest first: what the budget allows, or every one."""
        out = []
        while self.waiting and (all_now or self.limit.ready()):
            self.limit.allow()
            out.append(self.waiting.pop(0))
        return out
