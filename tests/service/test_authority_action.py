"""The service's action on the authority verdict, driven tick by tick (no network).

The controller here carries a stand-in monitor whose verdict the test sets (the monitor's
own behaviour is tests/control/test_authority.py; the whole chain over MAVLink is
tests/e2e/test_authority_mavlink.py). What reaches the wire is captured at the link.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from autopilot.clock import Tick
from autopilot.control.authority import AuthorityStatus
from autopilot.link import mavlink
from auv_common.settings import replace_path
from tests.service.test_service_tick import WireCapture, _frame

LOST = AuthorityStatus(health="lost", reason="no pitch response", response_effectiveness=0.03)
DEGRADED = AuthorityStatus(health="degraded", reason="weak", response_effectiveness=0.4)
OK = AuthorityStatus(response_effectiveness=0.9)


class Monitor:
    """Stands in for ``controller.authority``: the verdict is what the test says."""

    def __init__(self) -> None:
        self.verdict = OK

    def status(self) -> AuthorityStatus:
        return self.verdict


@pytest.fixture
def make_svc(make_config, tiny):
    from autopilot.service import Service

    def make(action: str = "alert", monitor: bool = True, **over: Any) -> Any:
        def factory(cfg, name):
            ctl = tiny(cfg=cfg, name=name)
            if monitor:
                ctl.authority = Monitor()
            return ctl

        cfg = make_config(
            9, clock="vehicle", target_depth_m=5.0, authority={"action": action, **over},
            failsafe={"stale_s": 0.2, "resume_ticks": 1, "safe_mode": "nose_up"},
        )  # fmt: skip
        s = Service(cfg, controller_factory=factory)
        s.pilot.output = WireCapture()
        s.pilot.output.reconfigure = lambda new: None  # the capture has no live settings
        s.texts = []
        s.gcs.statustext = lambda sev, text: s.texts.append((sev, text))
        s.sent = []
        s.link.send = lambda msg: s.sent.append(msg) or True
        s.rows = []
        s.on_tick = lambda tick, row: s.rows.append(row)
        return s

    return make


def _ticks(s, make_decoded, start_ms: int, n: int, custom_mode: int | None = None) -> int:
    ms = start_ms
    for _ in range(n):
        if custom_mode is not None and ms % 1000 == 0:  # the vehicle heartbeat, 1 Hz
            hb = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0,
                custom_mode, mavlink.MAV_STATE_ACTIVE, 3,
            )  # fmt: skip
            s.dispatch(make_decoded(hb), ms / 1000.0)
        s.tick(_frame(s, make_decoded, ms))
        ms += 50
    return ms


def _auth_texts(s) -> list[tuple[int, str]]:
    return [(sv, t) for sv, t in s.texts if t.startswith("Authority")]


def _set_modes(s) -> list[Any]:
    return [
        m
        for m in s.sent
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE
    ]


def test_each_health_change_is_announced_once_with_its_severity_and_recorded(
    make_svc, make_decoded
) -> None:
    s = make_svc()
    mon = s.controller.authority
    ms = _ticks(s, make_decoded, 0, 5)
    assert _auth_texts(s) == [] and s.rows[-1]["authority_health"] == 0.0
    assert s.rows[-1]["authority_effectiveness"] == 0.9
    mon.verdict = DEGRADED
    ms = _ticks(s, make_decoded, ms, 5)
    mon.verdict = OK
    ms = _ticks(s, make_decoded, ms, 5)
    mon.verdict = LOST
    ms = _ticks(s, make_decoded, ms, 5)
    sev = [(sv, t.split(":")[0].split(" (")[0]) for sv, t in _auth_texts(s)]
    assert sev == [
        (mavlink.MAV_SEVERITY_NOTICE, "Authority degraded"),
        (mavlink.MAV_SEVERITY_INFO, "Authority ok"),
        (mavlink.MAV_SEVERITY_CRITICAL, "Authority lost"),
    ]
    assert "no pitch response" in s.texts[-1][1]
    assert [r["authority_health"] for r in s.rows[::5]] == [0.0, 1.0, 0.0, 2.0]
    # after lost: the elevator at the safe position (nose_up here), mode authority_lost;
    # action alert: no mode change asked
    assert s.pilot.output.angles[-5:] == [-math.radians(5)] * 5
    assert {r["mode"] for r in s.rows[-5:]} == {"authority_lost"}
    assert _set_modes(s) == []
    values: dict[str, float] = {}
    s.gcs.named_values = lambda ms, v: values.update(v)
    s._publish_internals()
    assert values["auth"] == 2.0 and values["auth_eff"] == pytest.approx(0.03)


def test_a_controller_without_a_monitor_reads_ok_with_no_estimate(make_svc, make_decoded) -> None:
    s = make_svc(monitor=False)
    _ticks(s, make_decoded, 0, 5)
    assert s.mode == "control" and _auth_texts(s) == []
    assert all(r["authority_health"] == 0.0 for r in s.rows)
    assert all(math.isnan(r["authority_effectiveness"]) for r in s.rows)


def test_surface_is_asked_again_every_retry_s_and_reported_unconfirmed_after_attempts(
    make_svc, make_decoded
) -> None:
    s = make_svc("surface", retry_s=1.0, attempts=3)
    s.controller.authority.verdict = LOST
    _ticks(s, make_decoded, 0, 120, custom_mode=19)  # 6 s; the vehicle stays in MANUAL
    sent = _set_modes(s)
    assert len(sent) == 3
    assert all(m.param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED for m in sent)
    assert all(m.param2 == 9.0 and (m.target_system, m.target_component) == (1, 1) for m in sent)
    failed = [t for sv, t in s.texts if "NOT confirmed" in t]
    assert len(failed) == 1 and "after 3 requests" in failed[0]
    assert s.authority.stats["surface_not_confirmed"] == 1


def test_surface_confirmed_by_the_heartbeat_stops_the_requests(make_svc, make_decoded) -> None:
    s = make_svc("surface", retry_s=1.0, attempts=3)
    ms = _ticks(s, make_decoded, 0, 10, custom_mode=19)
    s.controller.authority.verdict = LOST
    ms = _ticks(s, make_decoded, ms, 5, custom_mode=19)  # requested at 0.5 s
    refused = mavlink.MAVLink_command_ack_message(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_FAILED, 0, 0, 1, 191
    )
    s.dispatch(make_decoded(refused), ms / 1000.0)
    ms = _ticks(s, make_decoded, ms, 20, custom_mode=19)  # asked again at 1.5 s
    _ticks(s, make_decoded, ms, 60, custom_mode=9)  # the vehicle is in SURFACE from 2 s
    assert len(_set_modes(s)) == 2
    assert s.authority.stats["set_mode_ack_refused"] == 1
    confirmed = [t for sv, t in s.texts if "SURFACE mode confirmed" in t]
    assert confirmed == ["SURFACE mode confirmed 1.5s after request (2 sent)"]


def test_switching_the_action_to_surface_live_after_a_loss_starts_surfacing(
    make_svc, make_decoded
) -> None:
    s = make_svc("alert")
    s.controller.authority.verdict = LOST
    ms = _ticks(s, make_decoded, 0, 10, custom_mode=19)
    assert _set_modes(s) == []
    s.live.reconfigure(replace_path(s.cfg, "authority.action", "surface", source="test"))
    _ticks(s, make_decoded, ms, 2, custom_mode=19)
    assert len(_set_modes(s)) == 1


def test_a_stale_tick_after_the_loss_keeps_retrying(make_svc, make_decoded) -> None:
    """Surfacing does not wait for good telemetry: the retry runs on every tick."""
    s = make_svc("surface", retry_s=0.5, attempts=2)
    s.controller.authority.verdict = LOST
    ms = _ticks(s, make_decoded, 0, 2, custom_mode=19)
    for _ in range(20):  # frames without sensor data: failsafe
        s.dispatch(make_decoded(mavlink.MAVLink_system_time_message(0, ms)), ms / 1000)
        s.tick(Tick(ms // 50, ms / 1000, 0.05, 0.0, vehicle_ms=ms))
        ms += 50
    assert s.mode == "failsafe"
    assert len(_set_modes(s)) == 2
