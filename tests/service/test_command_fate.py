"""The fate of elevator commands (autopilot.output.CommandFate) and the no_actuation state
(autopilot.actuation.ActuationWatch), tick by tick with no network: ACKs, echoes and
send results as the service hands them over."""

from __future__ import annotations

import math

import pytest

from autopilot.actuation import ActuationWatch
from autopilot.config import ActuationConfig
from autopilot.control.authority import AuthorityStatus
from autopilot.link import mavlink
from autopilot.output import CommandFate

T = 0.05  # tick period
SERVO = mavlink.MAV_CMD_DO_SET_SERVO
ACCEPTED, FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED
CFG = ActuationConfig()  # 10 ticks, 2 deg (0.035 rad), 0.3 s latency, 0.5 s, 3 s


def _fly(fate: CommandFate, n: int, t0: float, angle: float = 0.1, ack: int | None = ACCEPTED,
         echo: float | None = None, left: bool = True,
         undriven: str = "") -> list[str]:  # fmt: skip
    """``n`` ticks: verdict (before the command, as the service asks), command, answer."""
    out = []
    for k in range(n):
        t = t0 + k * T
        out.append(fate.verdict(t, echo, undriven).fate)
        fate.sent(t, angle, left, "" if left else "serial: write blocked 1.0s")
        if ack is not None:
            fate.on_ack(SERVO if fate.command is not None else 0, ack)
    return out


def test_servo_commands_acknowledged_are_accepted_and_a_refusal_is_seen_the_next_tick() -> None:
    fate = CommandFate("servo", CFG)
    assert _fly(fate, 3, 0.0) == ["pending", "accepted", "accepted"]
    got = _fly(fate, 3, 3 * T, ack=FAILED)  # SERVO9_FUNCTION changed: "Channel 9 in use"
    assert got == ["accepted", "refused", "refused"]
    assert "failed" in fate.verdict(6 * T, None).reason
    for result, name in ((mavlink.MAV_RESULT_DENIED, "denied"),
                         (mavlink.MAV_RESULT_UNSUPPORTED, "unsupported")):  # fmt: skip
        fate.on_ack(SERVO, result)
        v = fate.verdict(7 * T, None)
        assert (v.fate, name in v.reason) == ("refused", True)
    assert _fly(fate, 2, 8 * T) == ["refused", "accepted"]  # accepted again: good at once


def test_acks_of_other_commands_and_in_progress_are_not_answers() -> None:
    fate = CommandFate("servo", CFG)
    assert not fate.on_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, FAILED)
    fate.sent(0.0, 0.1, True)
    assert fate.on_ack(SERVO, mavlink.MAV_RESULT_IN_PROGRESS)
    assert fate.verdict(T, None).fate == "pending"


def test_no_ack_for_ack_timeout_ticks_is_unanswered_and_one_lost_ack_is_not() -> None:
    fate = CommandFate("servo", CFG)
    _fly(fate, 5, 0.0)
    fate.sent(5 * T, 0.1, True)  # this one's ACK is lost
    assert _fly(fate, 5, 6 * T) == ["accepted"] * 5
    got = _fly(fate, 12, 11 * T, ack=None)  # the vehicle stops reading
    assert got[:10] == ["accepted"] * 10 and got[10:] == ["unanswered"] * 2
    assert "no COMMAND_ACK for 12 commands" in fate.verdict(23 * T, None).reason
    fate.on_ack(SERVO, ACCEPTED)  # the backlog is read: its answers arrive
    assert fate.verdict(24 * T, None).fate == "accepted"


def test_a_command_that_did_not_leave_is_not_sent_and_does_not_wait_for_an_ack() -> None:
    fate = CommandFate("servo", CFG)
    _fly(fate, 2, 0.0)
    assert _fly(fate, 20, 2 * T, ack=None, left=False)[1:] == ["not_sent"] * 19
    assert "write blocked" in fate.verdict(22 * T, None).reason
    assert _fly(fate, 2, 22 * T)[1] == "accepted"


def test_an_echo_away_from_the_commands_for_echo_contradict_s_is_contradicted() -> None:
    fate = CommandFate("servo", CFG)
    # the echo follows the command within the tolerance: accepted
    assert set(_fly(fate, 20, 0.0, angle=0.2, echo=0.2 + 0.03)[1:]) == {"accepted"}
    # a fin echo stuck at 0 while +0.2 rad is commanded: 0.5 s, then contradicted
    got = _fly(fate, 20, 1.0, angle=0.2, echo=0.0)
    first = got.index("contradicted")
    assert first * T == pytest.approx(CFG.echo_contradict_s) and set(got[first:]) == {
        "contradicted"
    }
    v = fate.verdict(2.0, 0.0)
    assert "servo echo +0.0deg" in v.reason and "+11.5" in v.reason
    # a step of the command: the echo may show the previous one for echo_latency_s
    fate2 = CommandFate("servo", CFG)
    _fly(fate2, 10, 0.0, angle=-0.2, echo=-0.2)
    got = _fly(fate2, 20, 0.5, angle=0.2, echo=-0.2)  # the echo lags: 0.3 s allowed
    assert got[:6] == ["accepted"] * 6 and "contradicted" in got


def test_rc_override_has_the_echo_only() -> None:
    fate = CommandFate("rc_override", CFG)
    assert not fate.uses_ack
    assert _fly(fate, 3, 0.0, ack=None) == ["unconfirmed"] * 3  # no echo stream: no evidence
    assert set(_fly(fate, 30, 1.0, ack=None, echo=0.1)) == {"echoed"}
    got = _fly(fate, 30, 3.0, ack=None, angle=0.3, echo=0.1)
    assert got[-1] == "contradicted" and "unanswered" not in got


NOT_DRIVEN = "servo9 reads 0 (not driven)"


def test_an_echo_that_shows_the_output_not_driven_contradicts_commands_after_the_hold() -> None:
    """RC override the vehicle ignores from the start: its servo echo reads 0 all along."""
    fate = CommandFate("rc_override", CFG)
    got = _fly(fate, 40, 0.0, ack=None, angle=-0.1, undriven=NOT_DRIVEN)
    # the first verdict with a command out is at T; held echo_latency_s + echo_contradict_s
    # (0.8 s, 16 ticks) from it
    assert got[:17] == ["unconfirmed"] * 17 and set(got[17:]) == {"contradicted"}, got
    v = fate.verdict(40 * T, None, NOT_DRIVEN)
    assert v.reason == "servo echo servo9 reads 0 (not driven), commanded -5.7..-5.7deg for 1.9s"
    # the echo stream pauses (a busy link): no evidence either way, still contradicted
    assert set(_fly(fate, 10, 2.0, ack=None, angle=-0.1)) == {"contradicted"}
    # the vehicle takes the commands: the first echo that agrees ends it
    assert _fly(fate, 3, 2.5, ack=None, angle=-0.1, echo=-0.1) == ["echoed"] * 3
    # before the hold is over a gap ends the count: it starts again with the next one
    got = _fly(fate, 10, 3.0, ack=None, angle=-0.1, undriven=NOT_DRIVEN)
    got += _fly(fate, 2, 3.5, ack=None, angle=-0.1)
    got += _fly(fate, 10, 3.6, ack=None, angle=-0.1, undriven=NOT_DRIVEN)
    assert "contradicted" not in got, got


def test_the_first_ticks_before_the_vehicle_applies_the_first_command_are_not_a_fault() -> None:
    """ArduSub's servo reads 0 until the first command shows (DO_SET_SERVO: 1-2 of its
    main-loop ticks; RC override: 0.52 s measured, 10 ticks at 20 Hz); the stream keeps
    flowing; nothing before the first command is evidence."""
    for form in ("rc_override", "servo"):
        fate = CommandFate(form, CFG)
        ack = None if form == "rc_override" else ACCEPTED
        assert fate.verdict(0.0, None, NOT_DRIVEN).fate in ("unconfirmed", "pending")
        got = _fly(fate, 11, 0.0, ack=ack, undriven=NOT_DRIVEN)
        got += _fly(fate, 100, 11 * T, ack=ack, echo=0.1)
        assert not set(got) & {"contradicted", "refused", "unanswered"}, (form, got)
    # no command out at all: an undriven output contradicts nothing
    idle = CommandFate("rc_override", CFG)
    assert {idle.verdict(k * T, None, NOT_DRIVEN).fate for k in range(40)} == {"unconfirmed"}


def test_an_acknowledged_command_whose_output_reads_not_driven_is_contradicted() -> None:
    fate = CommandFate("servo", CFG)
    got = _fly(fate, 30, 0.0, undriven="servo9 reads 2400 (outside 1050..1950 us)")
    assert got[1:17] == ["accepted"] * 16 and set(got[17:]) == {"contradicted"}, got


def test_the_actuator_form_waits_for_its_own_ack() -> None:
    fate = CommandFate("actuator", CFG)
    fate.sent(0.0, 0.1, True)
    assert not fate.on_ack(SERVO, ACCEPTED)
    assert fate.on_ack(mavlink.MAV_CMD_DO_SET_ACTUATOR, mavlink.MAV_RESULT_UNSUPPORTED)
    assert fate.verdict(T, None).fate == "refused"


class _Gcs:
    def __init__(self) -> None:
        self.texts: list[tuple[int, str]] = []

    def statustext(self, sev: int, text: str) -> None:
        self.texts.append((sev, text))


class _Log:
    def __getattr__(self, name: str):
        return lambda *a, **k: None


def test_no_actuation_is_announced_once_escalates_after_critical_s_and_comes_back() -> None:
    gcs = _Gcs()
    watch = ActuationWatch(CFG, gcs, _Log())
    fate = CommandFate("servo", CFG)
    ok_status = AuthorityStatus(response_effectiveness=0.9)
    back = []
    t = 0.0
    for k in range(200):  # 10 s: refused from 1 s to 6 s
        t = k * T
        back.append(watch.update(fate.verdict(t, None), t))
        fate.sent(t, 0.1, True)
        fate.on_ack(SERVO, FAILED if 1.0 <= t < 6.0 else ACCEPTED)
        if watch.escalated:
            assert watch.authority_status(ok_status).health == "lost"
        else:
            assert watch.authority_status(ok_status) is ok_status
    sev = [s for s, _ in gcs.texts]
    assert sev == [mavlink.MAV_SEVERITY_WARNING, mavlink.MAV_SEVERITY_CRITICAL,
                   mavlink.MAV_SEVERITY_NOTICE], gcs.texts  # fmt: skip
    assert gcs.texts[0][1] == "No actuation: command refused by the vehicle (failed)"
    assert gcs.texts[1][1].startswith("No actuation for 3.0s")
    assert gcs.texts[2][1] == "Actuation back: commands accepted (none for 5.0s)"
    assert sum(back) == 1 and not watch.active and not watch.escalated
    assert watch.stats["no_actuation"] == 1 and watch.stats["fate_refused"] == 100
    assert math.isnan(watch.since_s)


def test_an_echo_stuck_where_the_commands_pass_stays_contradicted_until_it_moves() -> None:
    fate = CommandFate("rc_override", CFG)
    got = _fly(fate, 20, 0.0, ack=None, angle=-0.3, echo=0.0)  # ignored: echo stays at trim
    assert got[-1] == "contradicted"
    # commands that come back through trim: the stuck echo agrees, but proves nothing
    assert set(_fly(fate, 20, 1.0, ack=None, angle=0.0, echo=0.0)) == {"contradicted"}
    # the vehicle obeys again: the echo follows a command away from where it was stuck
    assert _fly(fate, 20, 2.0, ack=None, angle=-0.3, echo=-0.3)[-1] == "echoed"


def test_a_command_not_sent_is_the_failsafes_and_leaves_the_no_actuation_state_alone() -> None:
    gcs = _Gcs()
    watch = ActuationWatch(CFG, gcs, _Log())
    fate = CommandFate("servo", CFG)
    for k in range(40):  # unanswered from tick 10, not sent at ticks 20-24, unanswered after
        t = k * T
        watch.update(fate.verdict(t, None), t)
        left = not 20 <= k < 25
        fate.sent(t, 0.1, left, "" if left else "serial: /dev/ttyACM0 not draining")
        if k < 2:
            fate.on_ack(SERVO, ACCEPTED)
        if k in range(21, 26):
            assert watch.fate.fate == "not_sent" and not watch.active
    assert watch.active and watch.fate.fate == "unanswered"
    assert [t for _, t in gcs.texts] == ["No actuation: no COMMAND_ACK for 10 commands"]


def test_commands_nothing_confirms_are_said_once_after_critical_s_and_after_new_evidence() -> None:
    gcs = _Gcs()
    watch = ActuationWatch(CFG, gcs, _Log())
    fate = CommandFate("rc_override", CFG)
    said_at = []
    for k in range(200):  # no echo stream for 5 s, echoes 5-6 s, none after
        t = k * T
        echo = 0.1 if 100 <= k < 120 else None
        n = len(gcs.texts)
        watch.update(fate.verdict(t, echo), t)
        fate.sent(t, 0.1, True)
        assert not watch.active
        if len(gcs.texts) > n:
            said_at.append(k)
    notice = "Commands unconfirmed: no fresh servo echo (SERVO_OUTPUT_RAW): nothing confirms"
    assert gcs.texts == [(mavlink.MAV_SEVERITY_NOTICE, notice)] * 2, gcs.texts
    assert said_at == [60, 180]  # critical_s (3 s) after each start of it
    assert watch.stats["unconfirmed_said"] == 2 and watch.stats["fate_echoed"] == 20
