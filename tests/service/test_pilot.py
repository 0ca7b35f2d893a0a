"""The tick's work (autopilot.pilot) and the counters' sum (autopilot.counters), driven
directly: what one tick writes, says and counts."""

from __future__ import annotations

import math
from collections import Counter
from types import SimpleNamespace

import pytest

from autopilot.clock import Tick
from autopilot.commander import Announcement
from autopilot.counters import Tally
from autopilot.link import mavlink
from autopilot.pilot import Announcer
from tests.service.test_service_tick import WireCapture, _frame


@pytest.fixture
def svc(make_config, tiny):
    from autopilot.service import Service

    cfg = make_config(
        9, clock="vehicle", target_depth_m=5.0,
        failsafe={"stale_s": 0.2, "resume_ticks": 2, "safe_mode": "nose_up"},
    )  # fmt: skip
    s = Service(cfg, controller_factory=lambda c, n: tiny(cfg=c, name=n))
    s.pilot.output = WireCapture()
    s.texts = []
    s.gcs.statustext = lambda sev, text: s.texts.append(text)  # type: ignore[method-assign]
    s.rows = []
    s.on_tick = lambda tick, row: s.rows.append(row)
    return s


def test_an_input_event_is_written_in_the_next_row_and_only_there(svc, make_decoded) -> None:
    svc.tick(_frame(svc, make_decoded, 0))
    svc.depth_ref.refused("BARO_SPEC_GRAV", "BARO_SPEC_GRAV 7 above the maximum 1.1")
    svc.tick(_frame(svc, make_decoded, 50))
    svc.tick(_frame(svc, make_decoded, 100))
    events = [r["input_event"] for r in svc.rows]
    assert events == ["", "fc_param_refused: BARO_SPEC_GRAV 7 above the maximum 1.1", ""]


def test_each_row_names_why_its_tick_is_not_control(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    svc.tick(_frame(svc, make_decoded, 150, depth=math.nan))
    modes = [(r["mode"], r["failsafe_reason"]) for r in svc.rows]
    assert modes[0] == ("failsafe", "waiting for telemetry")  # resume_ticks 2: not yet
    assert modes[2] == ("control", "")
    assert modes[3] == ("failsafe", "depth non-finite")
    assert svc.rows[3]["elevator_cmd_rad"] == -math.radians(5)  # nose-up safe, as sent


def test_the_safe_command_on_the_way_out_is_sent_and_then_published(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    assert svc.pilot.internals(0)["elev_cmd"] != -math.radians(5)
    svc.pilot.safe()
    assert svc.pilot.output.angles[-1] == -math.radians(5)
    values = svc.pilot.internals(3)
    assert values["elev_cmd"] == -math.radians(5) and values["rejected"] == 3.0


def test_a_timed_out_tick_names_the_link_and_steps_no_controller(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    steps = len(svc.controller.steps)
    flown = svc.pilot.fly(Tick(3, 0.15, 0.05, 0.0, timed_out=True), 0.0)
    assert flown.status is None and len(svc.controller.steps) == steps
    assert flown.assessment.code == "link" and "no vehicle frame for 1s" in svc.failsafe.reason
    assert flown.cmd_rad == -math.radians(5) and svc.pilot.mode == "failsafe"


def test_rejections_sum_every_part_but_leave_out_a_vehicle_restart() -> None:
    parts = SimpleNamespace(
        link=SimpleNamespace(stats=Counter(bad_data=2, tx_msgs=100, rx_over_budget=1)),
        gcs=SimpleNamespace(stats=Counter(param_rejected=1, refused_unsigned_param_set=3)),
        telemetry=SimpleNamespace(rejected=Counter(depth_spike=2, vehicle_restart=1)),
    )
    stats = Counter(ignored_msgs=4, rate_requests=2, refused_fc_param=1)
    tally = Tally(pilot=None, clock=None, link=parts.link, telemetry=parts.telemetry,
                  gcs=parts.gcs, stats=stats)  # fmt: skip
    assert tally.rejections() == 2 + 1 + 1 + 3 + 2 + 4 + 1
    stats["handler_error"] += 1
    assert tally.rejections() == 15


def test_the_counters_report_every_part_by_name(svc, make_decoded) -> None:
    svc.tick(_frame(svc, make_decoded, 0))
    svc.dispatch(make_decoded(mavlink.MAVLink_param_request_list_message(1, 191), 255, 190), 0.1)
    got = svc.tally.counters()
    assert set(got) == {"ticks", "clock", "link", "failsafes", "telemetry_rejected", "gcs",
                        "service", "authority", "actuation"}  # fmt: skip
    assert got["ticks"] == 1 and got["gcs"]["param_list"] == 1
    assert got["failsafes"] == dict(svc.failsafe.counts)


def test_an_announcement_is_one_statustext_and_its_log_line() -> None:
    sent: list[tuple[int, str]] = []
    lines: list[tuple[str, str, dict]] = []

    class Log:
        def __getattr__(self, level: str):
            return lambda event, **fields: lines.append((level, event, fields))

    say = Announcer(SimpleNamespace(statustext=lambda sev, text: sent.append((sev, text))), Log())
    say(None)
    say(Announcement(mavlink.MAV_SEVERITY_NOTICE, "Autopilot stopping: elevator safe"))
    say(Announcement(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: x", "warning", "failsafe",
                     {"code": "range_depth"}))  # fmt: skip
    assert sent == [(mavlink.MAV_SEVERITY_NOTICE, "Autopilot stopping: elevator safe"),
                    (mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: x")]  # fmt: skip
    assert lines == [("warning", "failsafe", {"code": "range_depth"})]  # no event: no line
