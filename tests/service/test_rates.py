"""The message-rate request/ack machine (autopilot.rates.RateRequests)."""

from __future__ import annotations

from collections import Counter
from typing import Any

from autopilot.config import load
from autopilot.link import mavlink
from autopilot.rates import REQUEST_BURST, REQUEST_RETRY_S, UNACKED_TRIES, RateRequests
from autopilot.telemetry import Telemetry


class _Link:
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def send(self, msg: Any) -> bool:
        self.sent.append(msg)
        return True


class _Log:
    def info(self, event: str, **fields: Any) -> None:
        pass


class _Heard:
    """What the vehicle sends: nothing is missing (only the acknowledgements vary)."""

    def missing(self, requests: Any, now_s: float, grace_s: float) -> list[str]:
        return []


def _rates() -> tuple[RateRequests, _Link, Counter[str]]:
    cfg = load(None)
    tel = Telemetry(cfg.telemetry, cfg.output.pwm, 1, 1, frame_s=cfg.period_s)
    link, stats = _Link(), Counter[str]()
    return RateRequests(link, (1, 1), tel.requests(20.0, True), stats, _Log()), link, stats


def test_each_batch_asks_for_every_message_the_tick_needs_from_the_vehicle() -> None:
    rates, link, stats = _rates()
    rates.request("start")
    assert [m.command for m in link.sent] == [mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] * len(
        rates.requests
    )
    assert [(int(m.param1), int(m.param2)) for m in link.sent] == [
        (r.msg_id, r.interval_us) for r in rates.requests
    ]
    assert {(m.target_system, m.target_component) for m in link.sent} == {(1, 1)}
    assert stats["rate_requests"] == 1


def test_a_burst_beyond_the_limit_waits_as_pending_and_leaves_once_allowed() -> None:
    rates, link, stats = _rates()
    for _ in range(REQUEST_BURST + 4):
        rates.request("vehicle restart")
    assert len(link.sent) == REQUEST_BURST * len(rates.requests)
    assert stats["rate_requests_deferred"] == 4 and rates.pending == "vehicle restart"
    assert not rates.send_pending()  # the limit has not refilled yet
    rates.limit._tokens = 1.0  # one retry period later
    assert rates.send_pending() and rates.pending == ""
    assert len(link.sent) == (REQUEST_BURST + 1) * len(rates.requests)


def test_unacknowledged_batches_are_sent_again_a_bounded_number_of_times() -> None:
    rates, link, _ = _rates()
    rates.request("start")
    n = len(rates.requests)
    for _ in range(UNACKED_TRIES + 3):  # a vehicle that never acknowledges
        rates.limit._tokens = REQUEST_BURST
        rates.check(_Heard(), rates.last_request_s + REQUEST_RETRY_S)
    assert len(link.sent) == (1 + UNACKED_TRIES) * n
    rates.renew("vehicle found")  # found (or restarted): the tries start again
    assert rates.unacked_batches == 0 and len(link.sent) == (2 + UNACKED_TRIES) * n


def test_a_fully_acknowledged_batch_is_not_sent_again() -> None:
    rates, link, _ = _rates()
    rates.request("start")
    for _ in rates.requests:
        rates.on_ack()
    rates.check(_Heard(), rates.last_request_s + REQUEST_RETRY_S)
    assert len(link.sent) == len(rates.requests)
