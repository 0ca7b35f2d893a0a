"""The GCS side over loopback UDP: parameter protocol round trip, depth targets, heartbeat,
NAMED_VALUE_FLOAT and STATUSTEXT — against pymavlink's own mavutil, not our link."""

from __future__ import annotations

import math
from typing import Any

import pytest

from autopilot.link import mavlink

SVC = (1, 191)
GCS = (255, 190)


@pytest.fixture
def running(peer, make_config, service_thread, tiny):
    made: list = []

    def factory(cfg, name):
        c = tiny(cfg=cfg, name=name)
        made.append(c)
        return c

    cfg = make_config(peer.port, target_depth_m=5.0, gcs={"status_hz": 10.0})
    with service_thread(cfg, factory) as st:
        st.made = made
        hb = peer.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 191)
        assert hb is not None and hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        yield st


def _param_set(peer, name: str, value: float) -> None:
    peer.send(mavlink.MAVLink_param_set_message(1, 191, name.encode(), value, 9), *GCS)


def _pv(peer, name: str, timeout_s: float | None = None):
    if timeout_s is None:
        return peer.recv("PARAM_VALUE", cond=lambda m: m.param_id == name)
    return peer.recv("PARAM_VALUE", cond=lambda m: m.param_id == name, timeout_s=timeout_s)


@pytest.mark.timeout(30)
def test_param_list_read_and_set_round_trip(running, peer) -> None:
    peer.send(mavlink.MAVLink_param_request_list_message(1, 191), *GCS)
    seen: dict[int, str] = {}
    count = None
    while count is None or len(seen) < count:
        m = peer.recv("PARAM_VALUE", timeout_s=5)
        assert m is not None, f"only {len(seen)} of {count} parameters"
        count = m.param_count
        assert len(m.param_id) <= 16 and m.param_type == mavlink.MAV_PARAM_TYPE_REAL32
        seen[m.param_index] = m.param_id
    names = set(seen.values())
    assert {"AP_CONTROLLER", "AP_TARGET_M", "LAW_SW_GAIN", "PID_DEPTH_KP", "FS_STALE"} <= names
    assert sorted(seen) == list(range(count))

    peer.send(mavlink.MAVLink_param_request_read_message(1, 191, b"AP_TARGET_M", -1), *GCS)
    assert _pv(peer, "AP_TARGET_M").param_value == pytest.approx(5.0)

    _param_set(peer, "PID_DEPTH_KP", 0.2)
    assert _pv(peer, "PID_DEPTH_KP").param_value == pytest.approx(0.2)
    ctrl = running.made[-1]
    assert ctrl.reconfigured and ctrl.reconfigured[-1].pid.depth_kp_radpm == pytest.approx(0.2)

    # out of bounds: answered with the unchanged value, and the bound is named
    _param_set(peer, "PID_DEPTH_KP", 99.0)
    assert _pv(peer, "PID_DEPTH_KP").param_value == pytest.approx(0.2)
    txt = peer.recv("STATUSTEXT", cond=lambda m: "PID_DEPTH_KP" in m.text)
    assert txt is not None and "maximum 10" in txt.text

    # a tuple setting is tuned item by item
    _param_set(peer, "SURF_POLE2", -0.7)
    assert _pv(peer, "SURF_POLE2").param_value == pytest.approx(-0.7)
    assert ctrl.reconfigured[-1].surface.sliding_poles_per_s[1] == pytest.approx(-0.7)

    # angles travel in degrees
    _param_set(peer, "FS_MAX_PITCH", 30.0)
    assert _pv(peer, "FS_MAX_PITCH").param_value == pytest.approx(30.0)
    assert running.service.cfg.failsafe.max_pitch_rad == pytest.approx(math.radians(30))


@pytest.mark.timeout(30)
def test_controller_choice_switches_and_off_is_standby(running, peer) -> None:
    _param_set(peer, "AP_CONTROLLER", 3.0)  # pid
    assert _pv(peer, "AP_CONTROLLER").param_value == 3.0
    assert running.made[-1].name == "pid" and running.service.cfg.control.controller == "pid"
    _param_set(peer, "AP_CONTROLLER", 0.0)
    assert _pv(peer, "AP_CONTROLLER").param_value == 0.0
    hb = peer.recv(
        "HEARTBEAT",
        cond=lambda m: m.get_srcComponent() == 191 and m.system_status == mavlink.MAV_STATE_STANDBY,
    )
    assert hb is not None and hb.custom_mode == 0
    _param_set(peer, "AP_CONTROLLER", 7.0)  # not a controller
    assert _pv(peer, "AP_CONTROLLER").param_value == 0.0


@pytest.mark.timeout(30)
def test_depth_targets_are_range_checked_and_what_was_adopted_is_published(running, peer) -> None:
    mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    local = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 191, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 8.5, 0, 0, 0, 0, 0, 0, 0, 0
    )
    peer.send(local, *GCS)
    echo = peer.recv("POSITION_TARGET_LOCAL_NED")
    assert echo is not None and echo.z == pytest.approx(8.5)
    assert _pv(peer, "AP_TARGET_M").param_value == pytest.approx(8.5)

    glob = mavlink.MAVLink_set_position_target_global_int_message(
        0,
        1,
        191,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mask,
        0,
        0,
        -3.0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    peer.send(glob, *GCS)
    echo = peer.recv("POSITION_TARGET_LOCAL_NED", cond=lambda m: abs(m.z - 3.0) < 1e-6)
    assert echo is not None and running.service.live.target_depth_m == pytest.approx(3.0)

    too_deep = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 191, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 900.0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    peer.send(too_deep, *GCS)
    txt = peer.recv("STATUSTEXT", cond=lambda m: "refused" in m.text)
    assert txt is not None and "900" in txt.text
    assert running.service.live.target_depth_m == pytest.approx(3.0)


@pytest.mark.timeout(30)
def test_internals_are_published_with_short_names(running, peer) -> None:
    names = set()
    for _ in range(30):
        m = peer.recv("NAMED_VALUE_FLOAT", timeout_s=3)
        assert m is not None
        assert len(m.name) <= 10
        names.add(m.name)
    assert {"s", "a1", "a2", "b", "pred_err", "elev_cmd", "failsafe"} <= names


@pytest.mark.timeout(30)
def test_requests_from_sysids_outside_the_allow_list_get_no_answer_and_are_counted(
    peer, make_config, service_thread, tiny
) -> None:
    cfg = make_config(peer.port, target_depth_m=5.0, link={"allowed_sysids": [255]})
    with service_thread(cfg, lambda c, n: tiny(cfg=c, name=n)) as st:
        assert peer.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 191)
        peer.send(mavlink.MAVLink_param_set_message(1, 191, b"AP_TARGET_M", 9.0, 9), 42, 1)
        peer.send(mavlink.MAVLink_param_request_read_message(1, 191, b"NO_SUCH", -1), 42, 1)
        assert _pv(peer, "AP_TARGET_M", timeout_s=1.0) is None  # nothing sent in answer
        answer = peer.recv("STATUSTEXT", timeout_s=0.5, cond=lambda m: "Unknown" in m.text)
        assert answer is None
        assert st.service.gcs.stats["rejected_sysid"] == 2
        _param_set(peer, "AP_TARGET_M", 9.0)
        assert _pv(peer, "AP_TARGET_M").param_value == pytest.approx(9.0)


def test_parameter_table_covers_the_control_core_with_short_unique_names() -> None:
    from autopilot.config import load
    from autopilot.control.config import ControlConfig
    from autopilot.gcs import build_params
    from auv_common.settings import iter_params

    table = build_params(load(None))
    names = [d.name for d in table]
    assert len(names) == len(set(names)) and all(len(n) <= 16 for n in names)
    keys = {d.key for d in table}
    for info in iter_params(ControlConfig, prefix="control."):
        if info.key != "control.controller":
            assert info.key in keys, info.key
    for d in table:  # every wire value round-trips to the stored value
        if d.choices is None and d.kind is float and d.lo is not None and d.hi is not None:
            mid = (d.lo + d.hi) / 2
            assert d.to_wire(d.from_wire(mid)) == pytest.approx(mid)
    with pytest.raises(ValueError, match="above the maximum"):
        next(d for d in table if d.name == "AP_TARGET_M").from_wire(1e6)


def _recording_gcs() -> tuple[Any, list]:
    """A Gcs on the shipped config whose link keeps every message it is given."""
    from autopilot.config import load
    from autopilot.gcs import Gcs, build_params

    sent: list = []

    class Sink:
        def send(self, msg) -> None:
            sent.append(msg)

    cfg = load(None)
    return Gcs(Sink(), cfg.link, build_params(cfg), owner=None), sent


def test_statustext_is_rate_limited_and_long_text_is_chunked() -> None:
    from autopilot.gcs import STATUSTEXT_BURST, STATUSTEXT_RATE_HZ
    from autopilot.logs import RateLimit

    gcs, sent = _recording_gcs()
    gcs.statustext(mavlink.MAV_SEVERITY_INFO, "x" * 120)  # 3 chunks, one id
    assert [len(m.text) for m in sent] == [50, 50, 20]
    assert len({m.id for m in sent}) == 1 and [m.chunk_seq for m in sent] == [0, 1, 2]
    sent.clear()
    now = [0.0]
    gcs._events.limit = RateLimit(STATUSTEXT_RATE_HZ, STATUSTEXT_BURST, now=lambda: now[0])
    for i in range(50):
        gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"event {i}")
    # the burst leaves at once, the rest waits for the budget (nothing dropped) ...
    assert [m.text for m in sent] == [f"event {i}" for i in range(STATUSTEXT_BURST)]
    assert gcs.stats["statustext_delayed"] == 50 - STATUSTEXT_BURST
    now[0] += 1.0
    gcs.heartbeat(mavlink.MAV_STATE_ACTIVE, 1)  # ... and leaves, in order, as it refills
    texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
    assert texts == [f"event {i}" for i in range(STATUSTEXT_BURST + int(STATUSTEXT_RATE_HZ))]
    for _ in range(10):  # a heartbeat a second
        now[0] += 1.0
        gcs.heartbeat(mavlink.MAV_STATE_ACTIVE, 1)
    texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
    assert texts == [f"event {i}" for i in range(50)] and gcs.stats["statustext_suppressed"] == 0


def test_a_storm_of_events_drops_the_least_severe_first_and_says_the_rest_at_exit() -> None:
    from autopilot.gcs import STATUSTEXT_BURST, STATUSTEXT_PENDING_MAX
    from autopilot.logs import RateLimit

    gcs, sent = _recording_gcs()
    gcs._events.limit = RateLimit(1.0, STATUSTEXT_BURST, now=lambda: 0.0)  # the clock stands still
    for i in range(STATUSTEXT_BURST):
        gcs.statustext(mavlink.MAV_SEVERITY_INFO, f"burst {i}")
    storm = 3 * STATUSTEXT_PENDING_MAX
    for i in range(storm):  # a flapping input: a NOTICE every time, a WARNING every 4th
        severity = mavlink.MAV_SEVERITY_WARNING if i % 4 == 0 else mavlink.MAV_SEVERITY_NOTICE
        gcs.statustext(severity, f"storm {i}")
    assert gcs.stats["statustext_suppressed"] == storm - STATUSTEXT_PENDING_MAX
    gcs.heartbeat(mavlink.MAV_STATE_POWEROFF, 1)  # on the way out: every waiting one
    said = [m for m in sent if m.get_type() == "STATUSTEXT"][STATUSTEXT_BURST:]
    warnings = [m.text for m in said if m.severity == mavlink.MAV_SEVERITY_WARNING]
    assert warnings == [f"storm {i}" for i in range(0, storm, 4)]  # every WARNING, in order
    assert len(said) == STATUSTEXT_PENDING_MAX
    assert [int(m.text.split()[1]) for m in said] == sorted(int(m.text.split()[1]) for m in said)


def test_the_parameter_table_is_every_setting_declared_live() -> None:
    from autopilot.config import ServiceConfig, load
    from autopilot.gcs import KEY_CONTROLLER, KEY_TARGET, build_params
    from auv_common.settings import iter_params

    infos = {i.key: i for i in iter_params(ServiceConfig)}
    live = {k for k, i in infos.items() if i.live} - {"control.controller"}
    keys = {d.key for d in build_params(load(None))} - {KEY_CONTROLLER, KEY_TARGET}
    assert keys == live
    assert infos["failsafe.stale_s"].live and infos["gcs.status_hz"].live
    assert not infos["failsafe.min_depth_m"].live and not infos["link.connect"].live
    assert infos["control.law.elevator_limit_rad"].live  # the whole control section is live


def test_a_live_param_set_is_one_path_that_reconfigures_every_part(make_config, tiny) -> None:
    import math

    from autopilot.gcs import stored_value
    from autopilot.service import Service

    svc = Service(make_config(9), controller_factory=lambda c, n: tiny(cfg=c, name=n))
    by_name = svc.gcs.by_name
    assert svc.live.param_set(by_name["LAW_ELEV_LIM"], math.radians(5.0)) is None
    assert svc.pilot.output.limit_rad == pytest.approx(math.radians(5.0))  # the output followed
    assert svc.controller.reconfigured[-1].law.elevator_limit_rad == pytest.approx(
        math.radians(5.0)
    )
    assert svc.live.param_set(by_name["FS_STALE"], 0.3) is None
    assert svc.failsafe.cfg.stale_s == 0.3 and svc.cfg.failsafe.stale_s == 0.3
    assert svc.live.param_set(by_name["GCS_STATUS"], 2.0) is None
    assert stored_value(by_name["GCS_STATUS"], *svc.live.state()) == 2.0  # PARAM_VALUE
    assert svc.cfg.gcs.status_hz == 2.0  # what the status task reads

    def refuse(cfg) -> None:
        raise ValueError("the core refuses")

    svc.controller.reconfigure = refuse
    before = svc.cfg
    assert svc.live.param_set(by_name["FS_STALE"], 0.4) == "the core refuses"
    assert svc.cfg is before and svc.failsafe.cfg.stale_s == 0.3  # nothing applied
