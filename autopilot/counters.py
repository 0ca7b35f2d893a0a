"""Every part's counters, by part, and the one sum of the bad inputs rejected.

The parts count into their own ``Counter`` (the link, the GCS side, the telemetry, the
failsafe, the authority action, the actuation watch, the clock, and the service's own
``stats`` that the pilot, the depth reference and the rate requests share). :class:`Tally`
reads them: :meth:`Tally.counters` for the log (``stats`` every minute and at exit),
:meth:`Tally.rejections` for the flight record's and NAMED_VALUE_FLOAT's ``rejected``.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

# Counters (of the link, the GCS side and the service) that each mean one bad input
# rejected; with the telemetry's rejections and every ``refused_*`` they make
# Tally.rejections(), in the flight record and NAMED_VALUE_FLOAT ``rejected``.
REJECTION_KEYS = (
    "bad_data", "bad_signature", "unknown_msg", "parse_error", "rx_truncated", "rx_empty",
    "rejected_sysid", "targets_rejected", "param_rejected", "param_unknown",
    "commands_unsupported", "ignored_msgs", "handler_error", "rx_over_budget",
)  # fmt: skip
_REJECTION_SET = frozenset(REJECTION_KEYS)


class Tally:
    """The counters of one service's parts (each part is read, never written, here)."""

    def __init__(
        self,
        *,
        pilot: Any,
        clock: Any,
        link: Any,
        telemetry: Any,
        gcs: Any,
        stats: Counter[str],
    ) -> None:
        self.pilot, self.clock, self.link = pilot, clock, link
        self.telemetry, self.gcs, self.stats = telemetry, gcs, stats

    def counters(self) -> dict[str, Any]:
        """Every counter of every part (each rejection, failsafe, timing event), by part."""
        pilot = self.pilot
        return {
            "ticks": pilot.ticks,
            "clock": dict(self.clock.stats),
            "link": dict(self.link.stats),
            "failsafes": dict(pilot.failsafe.counts),
            "telemetry_rejected": dict(self.telemetry.rejected),
            "gcs": dict(self.gcs.stats),
            "service": dict(self.stats),
            "authority": dict(pilot.authority.stats),
            "actuation": dict(pilot.actuation.stats),
        }

    def rejections(self) -> int:
        """Every bad input rejected so far, of every kind (the record's ``rejected``)."""
        tel = sum(v for k, v in self.telemetry.rejected.items() if k != "vehicle_restart")
        parts = (self.link.stats, self.gcs.stats, self.stats)  # one pass over each (per tick)
        keys = _REJECTION_SET
        return tel + sum(
            v for c in parts for k, v in c.items() if k in keys or k.startswith("refused_")
        )
