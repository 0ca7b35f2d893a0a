"""The state values (failsafe, no_act, fallback) as NAMED_VALUE_FLOAT the tick they change."""

from __future__ import annotations

from types import SimpleNamespace

from autopilot.published import StateValues


class Sink:
    def __init__(self) -> None:
        self.sent: list[dict[str, float]] = []

    def named_values(self, _ms: int, values: dict[str, float]) -> None:
        self.sent.append(dict(values))


def test_a_state_shorter_than_a_status_period_is_published_the_tick_it_changes() -> None:
    """A lockstep run passes 3 s of no_actuation in milliseconds of wall clock, between two
    status publications: each change is sent by itself, the tick it happens, once."""
    gcs, state = Sink(), StateValues()
    acting = SimpleNamespace(active=False, escalated=False)
    refused = SimpleNamespace(active=True, escalated=False)
    critical = SimpleNamespace(active=True, escalated=True)
    ticks = [(True, acting), (False, acting), (False, acting), (False, refused),
             (False, refused), (False, critical), (False, acting)]  # fmt: skip
    for failsafe, actuation in ticks:
        state.publish(gcs, 0.0, failsafe, actuation, False)
    assert gcs.sent == [
        {"failsafe": 1.0, "no_act": 0.0, "fallback": 0.0},
        {"failsafe": 0.0},
        {"no_act": 1.0},
        {"no_act": 2.0},
        {"no_act": 0.0},
    ]
