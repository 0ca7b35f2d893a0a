"""Structured logging: JSON lines when stdout is not a terminal (journald), console otherwise.

Every event is one line with ``event``, ``level`` and an ISO timestamp plus its
key/value context, so ``journalctl -u autopilot -o cat | jq`` can filter it.
"""

from __future__ import annotations

import logging
import sys
from typing import IO, Any

import structlog

LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING}
LEVELS["error"] = logging.ERROR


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


def get(name: str = "autopilot") -> Any:
    """A bound logger carrying ``component=name``."""
    return structlog.get_logger().bind(component=name)
