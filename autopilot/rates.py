"""The message-rate request/ack machine: MAV_CMD_SET_MESSAGE_INTERVAL for every message
the tick needs, at start (real time only: in lockstep the vehicle-found batch, sent on the
HEARTBEAT of frame 0, is the first, so the SITL takes it in the same frame on every run),
when the vehicle is found or restarts, and again while one is missing, slow or
unacknowledged.

Bounded: at most ``REQUEST_BURST`` batches at once, then one every ``REQUEST_RETRY_S``
(a forged SYSTEM_TIME flip-flop once made 20,002 "restarts" and 60,006 requests); a
batch refused by the limit waits as ``pending`` and is sent by the heartbeat task as
soon as the limit allows, so a storm costs a bounded number of requests and a genuine
restart still gets its rates.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

from autopilot.link import mavlink
from autopilot.logs import RateLimit
from autopilot.telemetry import Request, Telemetry

REQUEST_RETRY_S = 2.0  # SET_MESSAGE_INTERVAL batches: at most one this often after the burst
REQUEST_BURST = 3  # batches at once (start, vehicle found, a restart)
UNACKED_TRIES = 5  # batches re-sent for a vehicle that never acknowledges them


class RateRequests:
    """The requests of one vehicle link; counts into ``stats`` (``rate_requests``,
    ``rate_requests_deferred``)."""

    def __init__(
        self,
        link: Any,
        vehicle: tuple[int, int],
        requests: list[Request],
        stats: Counter[str],
        log: Any,
    ) -> None:
        self.link = link
        self.vehicle = vehicle
        self.requests = requests
        self.stats = stats
        self.log = log
        self.last_request_s = -1e9
        self.limit = RateLimit(1.0 / REQUEST_RETRY_S, REQUEST_BURST)
        self.pending = ""  # why a batch refused by the limit is due
        self.acks = 0  # SET_MESSAGE_INTERVAL accepted since the last batch
        self.unacked_batches = 0

    def request(self, why: str) -> None:
        """Send one batch now if the limit allows, else remember it as pending."""
        if not self.limit.allow():
            self.stats["rate_requests_deferred"] += 1
            self.pending = why
            return
        self.pending = ""
        self.last_request_s = time.monotonic()
        self.acks = 0
        self.stats["rate_requests"] += 1
        for req in self.requests:
            self.link.send(
                mavlink.MAVLink_command_long_message(
                    self.vehicle[0], self.vehicle[1], mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    float(req.msg_id), float(req.interval_us), 0.0, 0.0, 0.0, 0.0, 0.0,
                )
            )  # fmt: skip
        self.log.info("requested message rates", why=why, n=len(self.requests))

    def renew(self, why: str) -> None:
        """The vehicle was found or restarted: every batch counts as unacknowledged again."""
        self.unacked_batches = 0
        self.request(why)

    def on_ack(self) -> None:
        """One SET_MESSAGE_INTERVAL accepted."""
        self.acks += 1

    def send_pending(self) -> bool:
        """The heartbeat task's first duty: a deferred batch once the limit allows."""
        if self.pending and self.limit.ready():
            self.request(self.pending)
            return True
        return False

    def check(self, telemetry: Telemetry, now: float) -> None:
        """Ask again for the messages missing or slow, or until every request is acked."""
        if now - self.last_request_s < REQUEST_RETRY_S:
            return
        missing = telemetry.missing(self.requests, now, REQUEST_RETRY_S)
        if missing:
            self.request("missing " + ",".join(missing))
        elif self.acks < len(self.requests) and self.unacked_batches < UNACKED_TRIES:
            # A request may have been lost (a router not yet up): ask again until the
            # vehicle has accepted every one (a vehicle that never acks: 5 tries).
            self.unacked_batches += 1
            self.request(f"{self.acks}/{len(self.requests)} acknowledged")
