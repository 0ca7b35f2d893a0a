"""The tick's mode policy (autopilot.commander): pure, state + events -> mode and announcements."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import commander as cmdr
from autopilot.commander import Commander


def test_a_disengaged_autopilot_is_off_whatever_the_failsafe_says() -> None:
    assert cmdr.plan(False, True, True, False, True) == cmdr.OFF
    assert cmdr.plan(False, False, False, True, False) == cmdr.OFF


def test_the_controller_steps_only_with_a_verdict_a_measurement_and_a_target() -> None:
    assert cmdr.plan(True, True, True, False, True) == cmdr.STEP
    assert cmdr.plan(True, False, True, False, True) == cmdr.FAILSAFE  # failsafe verdict
    assert cmdr.plan(True, True, False, False, True) == cmdr.FAILSAFE  # no measurement
    assert cmdr.plan(True, True, True, False, False) == cmdr.FAILSAFE  # no target yet


def test_a_fin_held_safe_by_the_actuation_watch_is_held_even_without_a_target() -> None:
    assert cmdr.plan(True, True, True, True, False) == cmdr.HOLD_SAFE
    assert cmdr.plan(True, False, True, True, True) == cmdr.FAILSAFE  # failsafe comes first


def test_a_stepped_controller_flies_unless_its_output_had_a_problem() -> None:
    assert cmdr.stepped_mode("", False) == cmdr.CONTROL
    assert cmdr.stepped_mode("", True) == cmdr.NO_ACTUATION  # a contradicting echo: flown on
    assert cmdr.stepped_mode("controller output non-finite", False) == cmdr.FAILSAFE
    assert cmdr.stepped_mode("controller error ValueError", True) == cmdr.FAILSAFE


def test_authority_lost_replaces_only_control() -> None:
    assert cmdr.authority_mode(cmdr.CONTROL, True) == cmdr.AUTHORITY_LOST
    assert cmdr.authority_mode(cmdr.CONTROL, False) == cmdr.CONTROL
    for mode in (cmdr.NO_ACTUATION, cmdr.FAILSAFE, cmdr.OFF):
        assert cmdr.authority_mode(mode, True) == mode


def test_a_flying_mode_whose_command_never_left_is_failsafe_and_forces_it() -> None:
    for mode in (cmdr.CONTROL, cmdr.AUTHORITY_LOST, cmdr.NO_ACTUATION):
        assert cmdr.sent_mode(mode, False) == (cmdr.FAILSAFE, True)
        assert cmdr.sent_mode(mode, True) == (mode, False)
    assert cmdr.sent_mode(cmdr.OFF, False) == (cmdr.OFF, False)  # trim: nothing claimed
    assert cmdr.sent_mode(cmdr.FAILSAFE, False) == (cmdr.FAILSAFE, False)  # already


def test_the_heartbeat_state_is_truthful_for_each_phase() -> None:
    st = cmdr.system_state
    assert st(True, True, 10, "", cmdr.CONTROL, False) == mavlink.MAV_STATE_POWEROFF
    assert st(False, False, 10, "", cmdr.OFF, False) == mavlink.MAV_STATE_STANDBY
    assert st(False, True, 0, "", cmdr.CONTROL, False) == mavlink.MAV_STATE_BOOT
    assert st(False, True, 5, "no_data", cmdr.FAILSAFE, False) == mavlink.MAV_STATE_BOOT
    assert st(False, True, 5, "missing_depth", cmdr.FAILSAFE, False) == mavlink.MAV_STATE_BOOT
    assert st(False, True, 5, "stale", cmdr.FAILSAFE, False) == mavlink.MAV_STATE_CRITICAL
    assert st(False, True, 5, "", cmdr.NO_ACTUATION, False) == mavlink.MAV_STATE_CRITICAL
    assert st(False, True, 5, "", cmdr.NO_ACTUATION, True) == mavlink.MAV_STATE_EMERGENCY
    assert st(False, True, 5, "", cmdr.AUTHORITY_LOST, False) == mavlink.MAV_STATE_ACTIVE
    assert st(False, True, 5, "", cmdr.CONTROL, False) == mavlink.MAV_STATE_ACTIVE


def test_failsafe_transitions_are_announced_critical_and_their_end_info() -> None:
    enter = cmdr.failsafe_announcement("enter", "depth stale 0.6s", "stale")
    assert (enter.severity, enter.text) == (
        mavlink.MAV_SEVERITY_CRITICAL,
        "Failsafe: depth stale 0.6s",
    )
    assert enter.fields == {"reason": "depth stale 0.6s", "code": "stale"}
    back = cmdr.failsafe_announcement("resume", "", "")
    assert (back.severity, back.text) == (
        mavlink.MAV_SEVERITY_INFO,
        "Failsafe cleared: control resumed",
    )


def test_the_identifier_fallback_is_said_once_per_change_and_marks_the_record() -> None:
    c = Commander()
    assert c.identifier(False, 1.0) == ("", None)  # healthy from the start: nothing said
    change, say = c.identifier(True, 2.0)
    assert change == "fallback" and say is not None
    assert (say.severity, say.text) == (
        mavlink.MAV_SEVERITY_WARNING,
        "Identifier fallback: nominal model",
    )
    assert c.identifier(True, 2.05) == ("", None)  # still in fallback: said once
    change, say = c.identifier(False, 9.0)
    assert (
        change == "reengaged" and say is not None and say.text == "Identifier estimates back in use"
    )


def test_the_speed_source_is_said_once_per_change_and_never_for_a_configured_speed() -> None:
    c = Commander()
    assert c.speed("config", True, 1.5, "") is None
    say = c.speed("vfr_hud", True, 1.5, "")
    assert say is not None and say.text == "Speed from vfr_hud"
    assert c.speed("vfr_hud", True, 1.5, "") is None
    say = c.speed("vfr_hud", False, 1.5, "stale 0.60s")
    assert say is not None and say.text == "Speed source lost: stale 0.60s; configured 1.50 m/s"
    assert say.severity == mavlink.MAV_SEVERITY_WARNING


def test_the_services_own_events_have_their_fixed_texts_and_severities() -> None:
    said = [
        cmdr.no_speed_source(1.5),
        cmdr.record_failing("/x: Permission denied", opened=False),
        cmdr.record_failing("No space left on device", opened=True),
        cmdr.stopping(),
        cmdr.heartbeat_lost(),
        cmdr.vehicle_restart("time went back"),
        cmdr.period_mismatch(100, 50.0),
    ]
    assert [(a.severity, a.text) for a in said] == [
        (mavlink.MAV_SEVERITY_NOTICE, "No speed source: configured 1.50 m/s"),
        (mavlink.MAV_SEVERITY_ERROR, "Flight record failing: no record"),
        (mavlink.MAV_SEVERITY_ERROR, "Flight record failing"),
        (mavlink.MAV_SEVERITY_NOTICE, "Autopilot stopping: elevator safe"),
        (mavlink.MAV_SEVERITY_WARNING, "Vehicle heartbeat lost"),
        (mavlink.MAV_SEVERITY_WARNING, "Vehicle restart: rates requested"),
        (mavlink.MAV_SEVERITY_WARNING, "Frame step 100ms != tick 50ms"),
    ]
    assert said[1].fields == {"error": "/x: Permission denied"} and said[3].event == ""
