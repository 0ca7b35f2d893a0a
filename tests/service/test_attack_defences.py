"""The defences against the attacks, each in the part that owns it (no network): freshness
in telemetry, send-ability in output/link, the receive budget in link, PARAM_SET types in
gcs, the one rate limiter in logs and its users. The attacks themselves run over UDP in
``tests/reliability/test_attacks.py``."""

from __future__ import annotations

import io
import itertools
import json
import math
import struct
import time

import pytest

from autopilot.config import FailsafeConfig, TelemetryConfig
from autopilot.failsafe import Failsafe
from autopilot.link import RX_FRAMES_PER_TURN, Link, mavlink
from autopilot.logs import LimitedLogger, RateLimit
from autopilot.telemetry import Telemetry
from auv_common.pressure import depth_to_press_hpa
from auv_common.pwm import PwmMap
from auv_common.wire import frame_span


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------- freshness


def _frame(
    tel: Telemetry,
    decoded,
    ms: int,
    sensors: bool = True,
    stamp: int | None = None,
    t_rx: float | None = None,
):
    """One lockstep frame at vehicle time ``ms``, arriving at ``t_rx`` (default: ms / 1000)."""
    at = ms if stamp is None else stamp
    t = ms / 1000.0 if t_rx is None else t_rx
    if sensors:
        p = depth_to_press_hpa(5.0, 101325.0, 1.0)
        tel.handle(decoded(mavlink.MAVLink_attitude_message(at, 0, 0.02, 0, 0, 0.01, 0)), t)
        tel.handle(decoded(mavlink.MAVLink_scaled_pressure2_message(at, p, 0, 2000)), t)
    tel.handle(decoded(mavlink.MAVLink_system_time_message(0, ms)), t)


def _stale_after(
    tel: Telemetry, fs: Failsafe, decoded, start_ms: int, times: list[int], t0_s: float = 0.0
) -> int:
    """Vehicle ms of the first frame (sensors silent) at which the failsafe says stale;
    frame ``ms`` arrives at ``t0_s + ms / 1000``."""
    for ms in times:
        _frame(tel, decoded, ms, sensors=False, t_rx=t0_s + ms / 1000.0)
        a = fs.assess(tel, 0.0, ms, True, 0.0)
        if not a.ok:
            assert a.code.startswith("stale_"), a
            return ms - start_ms
    raise AssertionError("never stale")


def test_a_vehicle_time_reset_cannot_keep_old_samples_fresh(make_decoded) -> None:
    cfg = TelemetryConfig(frozen_samples=0)
    tel = Telemetry(cfg, PwmMap(), 1, 1, frame_s=0.05, vehicle_clock=True)
    fs = Failsafe(FailsafeConfig(stale_s=0.5), TelemetryConfig())
    for ms in range(0, 3000, 50):
        _frame(tel, make_decoded, ms)
    assert fs.assess(tel, 0.0, 2950, True, 0.0).ok
    # the flight controller reboots: time starts again at 0 a second later, the sensors
    # are silent
    after = _stale_after(tel, fs, make_decoded, 0, list(range(0, 2000, 50)), t0_s=4.0)
    assert after <= 550  # stale_s + one frame, counted in frames
    assert tel.rejected["vehicle_restart"] == 1 and tel.boot == 1


def test_a_stamp_ahead_of_the_clock_is_not_believed(make_decoded) -> None:
    tel = Telemetry(TelemetryConfig(frozen_samples=0), PwmMap(), 1, 1, frame_s=0.05)
    fs = Failsafe(FailsafeConfig(stale_s=0.5), TelemetryConfig())
    for ms in range(0, 3000, 50):
        _frame(tel, make_decoded, ms)
    _frame(tel, make_decoded, 3000, stamp=3000 + 1_000_000)  # forged, then a dropout
    assert tel.rejected["stamp_ahead"] == 2  # ATTITUDE and SCALED_PRESSURE2
    assert tel.pitch.vehicle_ms == 2950  # stamped with the clock's (last SYSTEM_TIME) time
    assert tel.vehicle_ms == 3000  # the forged stamp did not move the vehicle time
    after = _stale_after(tel, fs, make_decoded, 3000, list(range(3050, 5000, 50)))
    assert after <= 550
    assert tel.rejected["vehicle_restart"] == 0  # and it made no false restart


def test_age_never_goes_negative_and_wall_age_is_arrival_time(make_decoded) -> None:
    tel = Telemetry(TelemetryConfig(), PwmMap(), 1, 1)
    _frame(tel, make_decoded, 1000, t_rx=0.0)
    s = tel.pitch
    assert tel.age_s(s, 0.0, 500, True) == 0.0  # the clock behind the stamp: not negative
    assert tel.age_s(s, -5.0, None, False) == 0.0  # wall clock: arrival time, never < 0
    assert tel.age_s(s, 2.0, None, False) == pytest.approx(2.0)


# ------------------------------------------------------------- what was sent


@pytest.fixture
def svc(make_config, tiny):
    from autopilot.service import Service

    from .test_service_tick import WireCapture

    cfg = make_config(9, clock="vehicle", target_depth_m=5.0, failsafe={"stale_s": 0.2})
    s = Service(cfg, controller_factory=lambda c, n: tiny(cfg=c, name=n))
    s.pilot.output = WireCapture()
    texts: list[str] = []
    s.gcs.statustext = lambda sev, text: texts.append(text)  # type: ignore[method-assign]
    s.texts = texts
    return s


def _tick(s, decoded, ms: int):
    from autopilot.clock import Tick

    _frame(s.telemetry, decoded, ms)
    s.clock.on_frame(ms, ms / 1000)
    return s.tick(Tick(ms // 50, ms / 1000, 0.05, 0.0, vehicle_ms=ms))


def test_a_link_that_cannot_send_is_failsafe_not_control_and_says_so_once(
    svc, make_decoded
) -> None:
    for ms in (0, 50, 100, 150):
        _tick(svc, make_decoded, ms)
    assert svc.mode == "control"
    svc.pilot.output.cannot_send = True
    svc.link.unable = lambda: "udpin: no peer to send to"  # type: ignore[method-assign]
    rows = []
    svc.on_tick = lambda tick, row: rows.append(row)
    for ms in range(200, 600, 50):
        _tick(svc, make_decoded, ms)
    assert all(r["mode"] == "failsafe" for r in rows), [r["mode"] for r in rows]
    assert all("cannot send: udpin: no peer" in r["failsafe_reason"] for r in rows)
    assert sum("cannot send" in t for t in svc.texts) == 1  # announced once, no flapping
    assert svc.stats["command_not_sent"] == len(rows)
    svc.pilot.output.cannot_send = False  # the link is back: control after resume_ticks
    for ms in range(600, 800, 50):
        _tick(svc, make_decoded, ms)
    assert svc.mode == "control"


def test_a_send_failure_without_a_known_cause_is_named_too(svc, make_decoded) -> None:
    for ms in (0, 50, 100, 150):
        _tick(svc, make_decoded, ms)
    rows = []
    svc.on_tick = lambda tick, row: rows.append(row)
    svc.pilot.output.cannot_send = True
    svc.link.unable = lambda: ""  # type: ignore[method-assign]  # e.g. a sendto error
    _tick(svc, make_decoded, 200)
    assert rows[-1]["mode"] == "failsafe"
    assert rows[-1]["failsafe_reason"] == "cannot send: the link failed to send it"


def test_link_unable_names_why_nothing_can_leave() -> None:
    udpin = Link("udpin:127.0.0.1:0", on_message=lambda m, t: None)
    assert "not connected" in udpin.unable()
    udpin._transport = object()  # bound, but nobody has sent yet
    assert "no peer" in udpin.unable()
    udpin._peer = ("127.0.0.1", 9)
    assert udpin.unable() == ""


# ------------------------------------------------------------- receive budget


def test_frame_span_cuts_at_frame_boundaries_within_the_budget() -> None:
    enc = mavlink.MAVLink(None, 1, 1)
    att = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(enc)
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0).pack(enc)
    data = att + hb + b"junk" + att
    assert frame_span(data, 64, 10_000) == (len(data), 4)
    assert frame_span(data, 2, 10_000) == (len(att) + len(hb), 2)
    assert frame_span(data, 64, len(att) + 3) == (len(att), 1)


def test_a_datagram_beyond_the_budget_is_cut_before_parsing_and_counted() -> None:
    got: list = []
    link = Link("udpin:127.0.0.1:0", on_message=lambda m, t: got.append(m))
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0).pack(mavlink.MAVLink(None, 9, 1))
    link.feed_datagram(hb * 5000)
    assert len(got) == RX_FRAMES_PER_TURN
    assert link.stats["rx_over_budget"] == 1
    assert link.stats["rx_budget_dropped_bytes"] == len(hb) * (5000 - RX_FRAMES_PER_TURN)
    assert link.stats["rx_truncated"] == 0  # cut at a frame boundary


@pytest.mark.timeout(10)
def test_each_datagram_has_its_own_budget_and_schedules_no_loop_callback() -> None:
    import asyncio

    got: list = []
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0).pack(mavlink.MAVLink(None, 9, 1))

    async def main() -> int:
        link = Link("udpin:127.0.0.1:0", on_message=lambda m, t: got.append(m))
        link._loop = loop = asyncio.get_running_loop()
        link.feed_datagram(hb * 100)
        link.feed_datagram(hb * 100)  # asyncio reads one datagram per turn: its own budget
        return len(loop._ready)  # type: ignore[attr-defined]

    pending = asyncio.run(main())
    assert len(got) == 2 * RX_FRAMES_PER_TURN
    assert pending == 0  # no timer renews a budget: no extra event-loop pass per frame


# ------------------------------------------------------------- PARAM_SET types


def _param(name: str):
    from autopilot.config import load
    from autopilot.gcs import build_params

    return next(d for d in build_params(load(None)) if d.name == name)


def _bytes(value: int, fmt: str = "<i") -> bytes:
    return struct.pack(fmt, value).ljust(4, b"\0")


def test_param_set_value_is_decoded_by_its_declared_type() -> None:
    lim, ctl, ticks = _param("LAW_ELEV_LIM"), _param("AP_CONTROLLER"), _param("FS_RESUME_TICKS")
    assert lim.wire_value(struct.pack("<f", 10.0), mavlink.MAV_PARAM_TYPE_REAL32) == 10.0
    with pytest.raises(ValueError, match="LAW_ELEV_LIM: param_type INT32 refused"):
        lim.wire_value(_bytes(10), mavlink.MAV_PARAM_TYPE_INT32)
    assert ctl.wire_value(_bytes(3), mavlink.MAV_PARAM_TYPE_INT32) == 3.0  # byte-wise
    assert ticks.wire_value(_bytes(7, "<B"), mavlink.MAV_PARAM_TYPE_UINT8) == 7.0
    assert ticks.wire_value(_bytes(-2, "<h"), mavlink.MAV_PARAM_TYPE_INT16) == -2.0
    for bad in (mavlink.MAV_PARAM_TYPE_REAL64, mavlink.MAV_PARAM_TYPE_INT64, 99):
        with pytest.raises(ValueError, match="refused"):
            ticks.wire_value(_bytes(1), bad)
    # the bytes past a narrow type must be zero (or its sign extension): -inf as a float is
    # 00 00 80 ff, which is no UINT8 (read as one it would be 0: "off" for AP_CONTROLLER)
    minus_inf = struct.pack("<f", -math.inf)
    with pytest.raises(ValueError, match="are not a UINT8"):
        ctl.wire_value(minus_inf, mavlink.MAV_PARAM_TYPE_UINT8)
    assert ticks.wire_value(struct.pack("<i", -2), mavlink.MAV_PARAM_TYPE_INT8) == -2.0


# ------------------------------------------------------------- rate limits


def test_rate_limit_is_a_token_bucket() -> None:
    clock = Clock()
    limit = RateLimit(2.0, 3, now=clock)
    assert [limit.allow() for _ in range(5)] == [True, True, True, False, False]
    assert limit.take_suppressed() == 2 and limit.suppressed == 0
    clock.t = 0.5  # one token back at 2 Hz
    assert limit.ready() and limit.allow() and not limit.allow()
    with pytest.raises(ValueError):
        RateLimit(0.0, 1)


def test_limited_logger_keeps_one_line_per_kind_per_interval_with_a_count() -> None:
    import structlog

    out = io.StringIO()
    structlog.configure(
        processors=[structlog.processors.JSONRenderer()],
        logger_factory=structlog.PrintLoggerFactory(out),
    )
    clock = Clock()
    log = LimitedLogger(structlog.get_logger(), rate_hz=1.0, burst=2, now=clock)
    for _ in range(1000):
        log.info("parameter set", name="AP_TARGET_M")
        log.warning("other kind")
    clock.t = 1.0
    log.info("parameter set", name="AP_TARGET_M")
    clock.t = 2.0
    log.warning("other kind")
    log.flush()
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    kinds = [x["event"] for x in lines]
    assert kinds.count("parameter set") == 3 and kinds.count("other kind") == 3
    assert lines[4]["suppressed"] == 998  # the next line of a kind says how many were held
    assert not any(x["event"] == "log lines suppressed" for x in lines)  # nothing pending
    structlog.reset_defaults()


def test_answers_have_their_own_budget_per_sender_and_events_keep_theirs(make_decoded) -> None:
    from autopilot.config import load
    from autopilot.gcs import ANSWER_BURST, Gcs, build_params

    sent: list = []

    class Sink:
        def send(self, msg) -> bool:
            sent.append(msg)
            return True

    cfg = load(None)
    gcs = Gcs(Sink(), cfg.link, build_params(cfg), owner=None)
    read = mavlink.MAVLink_param_request_read_message(1, 191, b"NO_SUCH", -1)
    for _ in range(100):
        gcs.handle(make_decoded(read, 77, 190))
    unknown = [m for m in sent if m.get_type() == "STATUSTEXT"]
    assert len(unknown) == ANSWER_BURST and gcs.stats["answer_suppressed"] == 100 - ANSWER_BURST
    gcs.statustext(mavlink.MAV_SEVERITY_INFO, "Failsafe cleared: control resumed")
    assert sent[-1].text == "Failsafe cleared: control resumed"  # untouched by the flood


def test_rate_requests_are_bounded_in_a_restart_storm(svc, make_decoded) -> None:
    sent: list = []
    svc.link.send = lambda m: sent.append(m) or True  # type: ignore[method-assign]
    st = mavlink.MAVLink_system_time_message
    t0 = time.monotonic()
    t_rx = itertools.count(0.0, 0.25)  # arrivals a quarter second apart: each time believed
    for _ in range(2000):  # 2000 forged restarts at once, each confirmed by its next frame
        for ms in (100_000, 100_050, 0, 50):  # a jump ahead, then back to 0: a restart
            svc.dispatch(make_decoded(st(0, ms)), next(t_rx))
    elapsed_s = time.monotonic() - t0
    reqs = [m for m in sent if getattr(m, "command", None) == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    from autopilot.rates import REQUEST_BURST, REQUEST_RETRY_S

    assert svc.telemetry.rejected["vehicle_restart"] == 2000
    # the burst, then one batch per REQUEST_RETRY_S of the (wall-clock) storm: a busy
    # machine stretches the storm, and the limit lets a batch through per period
    batches = REQUEST_BURST + int(elapsed_s / REQUEST_RETRY_S)
    assert len(reqs) % len(svc.rates.requests) == 0
    assert REQUEST_BURST * len(svc.rates.requests) <= len(reqs) <= batches * len(svc.rates.requests)
    assert svc.stats["rate_requests_deferred"] > 1900
    assert svc.rates.pending == "vehicle restart"  # sent when the limit allows


@pytest.mark.timeout(30)
def test_waiting_for_vehicle_is_logged_until_the_first_heartbeat(
    peer, make_config, service_thread, tiny, monkeypatch
) -> None:
    import time

    from autopilot import service as service_mod

    monkeypatch.setattr(service_mod, "WAITING_LOG_S", 0.5)
    lines: list[tuple[float, str, dict]] = []

    class Recorder:
        def __getattr__(self, level):
            return lambda event, **kw: lines.append((time.monotonic(), event, kw))

    cfg = make_config(peer.port)
    st = service_thread(cfg, lambda c, n: tiny(cfg=c, name=n))
    st.service.log = LimitedLogger(Recorder())
    with st:
        time.sleep(2.6)  # the heartbeat task runs at 1 Hz: lines at about 1 s and 2 s
        assert peer.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 191)
        hb = mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)
        peer.send(hb)
        t_hb = time.monotonic()
        time.sleep(1.5)
    waiting = [(t, kw) for t, event, kw in lines if event == "waiting for vehicle"]
    assert 2 <= len(waiting) <= 3, waiting
    assert all(kw["url"] == cfg.link.connect for _, kw in waiting)
    assert all(t < t_hb + 0.1 for t, _ in waiting), waiting  # none after the heartbeat
    assert any(event == "vehicle found" for _, event, _ in lines)


def test_a_stream_burst_over_the_budget_is_delayed_not_lost() -> None:
    """Serial/TCP: a burst (e.g. after a scheduling pause) is parsed over several turns."""
    got: list = []
    link = Link("tcp:127.0.0.1:9", on_message=lambda m, t: got.append(m))
    enc = mavlink.MAVLink(None, 1, 1)
    att = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(enc)
    link.feed(att * 500 + att[:10])  # outside a loop every slice is its own turn
    assert len(got) == 500 and link.stats.get("rx_backlog_dropped_bytes", 0) == 0
    link.feed(att[10:])  # the frame split across reads completes
    assert len(got) == 501
    link.feed(b"\x00" * 40_000)  # junk longer than a turn's byte budget still drains
    link.feed(att)
    assert len(got) == 502 and not link._backlog


@pytest.mark.timeout(10)
def test_a_stream_backlog_is_drained_one_slice_per_loop_turn() -> None:
    import asyncio

    got: list = []
    enc = mavlink.MAVLink(None, 1, 1)
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0).pack(enc)

    async def main() -> list[int]:
        link = Link("tcp:127.0.0.1:9", on_message=lambda m, t: got.append(m))
        link._loop = asyncio.get_running_loop()
        link.feed(hb * (3 * RX_FRAMES_PER_TURN))
        seen = [len(got)]
        for _ in range(4):
            await asyncio.sleep(0)
            seen.append(len(got))
        return seen

    seen = asyncio.run(main())
    assert seen[0] == RX_FRAMES_PER_TURN  # the first turn: one budget's worth
    assert seen[-1] == 3 * RX_FRAMES_PER_TURN  # the rest on the next turns, nothing lost
