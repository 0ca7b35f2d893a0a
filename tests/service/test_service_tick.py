"""The tick itself, driven directly (no network): what reaches the controller and the wire."""

from __future__ import annotations

import math

import pytest

from autopilot.clock import Tick
from autopilot.link import mavlink
from autopilot.output import Sent
from auv_common.pressure import depth_to_press_hpa


class WireCapture:
    """Stands in for the elevator output: records every angle commanded."""

    form = "servo"
    limit_rad = math.radians(20)

    def __init__(self) -> None:
        self.angles: list[float] = []
        self.cannot_send = False  # True: nothing leaves (the link could not send)

    def command(self, angle_rad: float) -> Sent:
        assert math.isfinite(angle_rad)
        self.angles.append(angle_rad)
        return Sent(angle_rad, 1500.0, sent=not self.cannot_send)


@pytest.fixture
def svc(make_config, tiny):
    from autopilot.service import Service

    made: list = []

    def factory(cfg, name):
        made.append(tiny(cfg=cfg, name=name))
        return made[-1]

    cfg = make_config(
        9, clock="vehicle", target_depth_m=5.0,
        failsafe={"stale_s": 0.2, "resume_ticks": 2, "safe_mode": "nose_up"},
    )  # fmt: skip
    s = Service(cfg, controller_factory=factory)
    s.pilot.output = WireCapture()
    s.made = made
    sent: list = []
    s.gcs.statustext = lambda sev, text: sent.append(text)  # type: ignore[method-assign]
    s.texts = sent
    return s


def _frame(s, make_decoded, ms: int, depth: float = 5.0, pitch: float = 0.02) -> Tick:
    p = depth_to_press_hpa(depth, 101325.0, 1.0)
    for msg in (
        mavlink.MAVLink_attitude_message(ms, 0, pitch, 0, 0, 0.01, 0),
        mavlink.MAVLink_scaled_pressure2_message(ms, p, 0, 2000),
        mavlink.MAVLink_system_time_message(0, ms),
    ):
        s.dispatch(make_decoded(msg), ms / 1000.0)
    return Tick(ms // 50, ms / 1000.0, 0.05, 0.0, vehicle_ms=ms)


def test_bad_input_never_reaches_the_controller_and_the_wire_gets_the_safe_angle(
    svc, make_decoded
) -> None:
    ctrl = svc.made[-1]
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    assert svc.mode == "control" and len(ctrl.steps) == 2  # resumes after 2 good ticks
    svc.tick(_frame(svc, make_decoded, 150, depth=math.nan))
    svc.tick(_frame(svc, make_decoded, 200, pitch=math.inf))
    assert len(ctrl.steps) == 2  # nothing non-finite was stepped
    assert svc.pilot.output.angles[-2:] == [-math.radians(5), -math.radians(5)]  # nose-up safe
    assert any("Failsafe: depth non-finite" in t for t in svc.texts)
    assert all(math.isfinite(m.depth_m) and math.isfinite(m.pitch_rad) for m, _, _ in ctrl.steps)
    resets = ctrl.resets
    for ms in (250, 300, 350):
        svc.tick(_frame(svc, make_decoded, ms))
    assert svc.mode == "control" and ctrl.resets == resets + 1  # clean resume
    assert any("cleared" in t for t in svc.texts)


def test_stale_data_goes_safe_after_stale_s_of_vehicle_time(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    # frames keep coming but without the sensors (a dropout)
    modes = []
    for ms in range(150, 500, 50):
        svc.dispatch(make_decoded(mavlink.MAVLink_system_time_message(0, ms)), ms / 1000)
        svc.tick(Tick(ms // 50, ms / 1000, 0.05, 0.0, vehicle_ms=ms))
        modes.append((ms, svc.mode))
    first_safe = next(ms for ms, m in modes if m == "failsafe")
    assert first_safe == 350  # last sample at 100 ms, stale_s 0.2: safe at the first tick > 300


def test_non_finite_controller_output_becomes_the_safe_position(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    svc.made[-1].out_rad = math.nan
    svc.tick(_frame(svc, make_decoded, 150))
    assert svc.pilot.output.angles[-1] == -math.radians(5) and svc.mode == "failsafe"


def test_identifier_fallback_is_reported(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    svc.made[-1].fallback = True
    svc.tick(_frame(svc, make_decoded, 150))
    assert svc.pilot.fallback and any("fallback" in t for t in svc.texts)


def test_link_timeout_tick_is_safe(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    svc.tick(Tick(3, 0.15, 0.05, 0.0, timed_out=True))
    assert svc.mode == "failsafe" and "no vehicle frame" in svc.failsafe.reason


def test_rates_are_requested_again_after_a_vehicle_reboot(svc, make_decoded) -> None:
    sent: list = []
    svc.link.send = sent.append  # type: ignore[method-assign]
    hb = mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)
    svc.dispatch(make_decoded(hb), 0.0)  # vehicle found: one batch
    frame = mavlink.MAVLink_system_time_message
    for k, ms in enumerate((90_000, 90_050, 20)):  # the vehicle's frames; then it rebooted
        svc.dispatch(make_decoded(frame(0, ms)), 0.1 * k)
    assert not any("Vehicle restart" in t for t in svc.texts)  # held until the next frame
    svc.dispatch(make_decoded(frame(0, 70)), 0.4)  # continues the new boot: another batch
    reqs = [m for m in sent if getattr(m, "command", None) == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    n = len(svc.rates.requests)
    assert len(reqs) == 2 * n
    assert {int(m.param1) for m in reqs} == {30, 137, 36, 2}
    assert any("Vehicle restart" in t for t in svc.texts)


def test_a_controller_exception_keeps_the_service_alive_and_safe(svc, make_decoded) -> None:
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))

    def boom(*_args):
        raise ZeroDivisionError("bug in the core")

    svc.made[-1].step = boom
    svc.tick(_frame(svc, make_decoded, 150))
    assert svc.mode == "failsafe" and svc.pilot.output.angles[-1] == -math.radians(5)
    assert svc.stats["controller_error"] == 1
    assert "ZeroDivisionError" in svc.failsafe.reason


def test_a_failing_status_snapshot_after_the_send_makes_the_next_tick_safe(
    svc, make_decoded
) -> None:
    """The status snapshot is taken after the command left: a failure there cannot
    unsend it, so the record keeps what was sent and the following tick is failsafe."""
    for ms in (0, 50, 100):
        svc.tick(_frame(svc, make_decoded, ms))
    controlled = svc.pilot.output.angles[-1]

    def boom():
        raise ZeroDivisionError("bug in the snapshot")

    svc.made[-1].status = boom
    rows = []
    svc.on_tick = lambda tick, row: rows.append(row)
    svc.tick(_frame(svc, make_decoded, 150))
    assert rows[-1]["mode"] == "control" and svc.stats["controller_error"] == 1
    assert math.isfinite(svc.pilot.output.angles[-1])
    svc.tick(_frame(svc, make_decoded, 200))
    assert svc.mode == "failsafe" and svc.pilot.output.angles[-1] == -math.radians(5)
    assert "ZeroDivisionError" in svc.failsafe.reason
    assert rows[-1]["mode"] == "failsafe" and controlled != -math.radians(5)
