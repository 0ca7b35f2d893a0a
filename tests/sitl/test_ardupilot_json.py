"""The JSON physics interface for an ArduPilot SITL (``auv-sitl --ardupilot-json``):
servo packets in, one JSON line per frame out, kinematics the firmware's EKF can follow."""

from __future__ import annotations

import itertools
import json
import math
import socket
import struct
import time
from pathlib import Path

import pytest
import yaml

from auv_lab.processes import Child, children, console_script, start
from sitl.ardupilot_json import (
    GRAVITY_MPS2,
    MAGIC_16,
    MAGIC_32,
    JsonPhysics,
    ServoPacket,
    decode_packet,
    parse_address,
)
from sitl.config import load_sitl_config
from sitl.scenario import scenario_from_mapping

CFG = load_sitl_config()
PAPERISH = {
    "name": "dive",
    "duration_s": 6.0,
    "noise": False,
    "initial": {"depth_m": 0.0, "speed_mps": 1.5},
    "events": [
        {"time_s": 0.0, "kind": "depth_target", "depth_m": 10.0},
        {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
    ],
}


def _physics(body: dict | None = None, hold_s: float = 1.0, **kw) -> JsonPhysics:
    scenario = scenario_from_mapping(body or PAPERISH, "test")
    return JsonPhysics(CFG, scenario, seed=1, servo=9, hold_s=hold_s, **kw)


def _packet(count: int, pwm9: int = 0, rate: int = 400) -> ServoPacket:
    pwm = [1500] * 8 + [pwm9] + [0] * 7
    return ServoPacket(rate, count, tuple(pwm))


def _state(reply: bytes) -> dict:
    return json.loads(reply)


def test_reply_is_one_json_line_without_spaces_after_colons() -> None:
    reply = _physics().on_packet(_packet(1))
    assert reply.endswith(b"\n") and reply.count(b"\n") == 1
    assert b": " not in reply and b" " not in reply
    state = _state(reply)
    assert set(state) == {"timestamp", "imu", "position", "quaternion", "velocity"}
    assert set(state["imu"]) == {"gyro", "accel_body"}
    # at rest level: the accelerometer reads the gravity reaction, up (-z in FRD)
    assert state["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_MPS2])
    assert state["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0])


def test_physics_time_follows_each_packets_frame_rate_and_resent_frames_do_not_advance() -> None:
    phys = _physics(hold_s=100.0)
    times = [_state(phys.on_packet(_packet(c, rate=r)))["timestamp"] for c, r in
             ((1, 1200), (2, 1200), (3, 800), (3, 800), (4, 400))]  # fmt: skip
    assert times == pytest.approx([0.0, 1 / 1200, 1 / 1200 + 1 / 800, 1 / 1200 + 1 / 800,
                                   1 / 1200 + 1 / 800 + 1 / 400], abs=1e-9)  # fmt: skip
    assert phys.stats["frames_resent"] == 1


def test_vehicle_cruises_level_at_the_surface_until_the_dive_starts() -> None:
    phys = _physics(hold_s=0.5)
    count = 0
    for count in range(1, 200):  # 0.5 s at 400 Hz
        s = _state(phys.on_packet(_packet(count, pwm9=1900)))
    assert not phys.diving
    assert s["position"][2] == 0.0 and s["velocity"] == pytest.approx([1.5, 0.0, 0.0])
    assert s["position"][0] == pytest.approx(1.5 * 198 / 400)
    phys.on_packet(_packet(count + 1, pwm9=1900))
    phys.on_packet(_packet(count + 2, pwm9=1900))
    assert phys.diving and phys.dive_time_s == pytest.approx(0.5)


def test_signal_starts_the_dive_at_the_next_frame() -> None:
    phys = _physics(hold_s=1000.0)
    phys.on_packet(_packet(1))
    phys.start_dive()
    phys.on_packet(_packet(2))
    assert phys.diving and phys.dive_time_s == pytest.approx(1 / 400)


def test_elevator_follows_servo_9_through_the_pwm_map() -> None:
    records: list[dict] = []
    phys = _physics(hold_s=0.0025, record=records.append)
    for count in range(1, 40):
        phys.on_packet(_packet(count, pwm9=1700))  # +10 deg of the +-20 deg map
    assert records[-1]["fin_cmd_rad"] == pytest.approx(math.radians(10.0))
    assert records[-1]["fin_rad"] > math.radians(5.0)  # the lag follows
    # one physics step per frame, the record on the scenario clock from the dive
    assert records[0]["t_s"] == pytest.approx(1 / 400)
    assert [r["t_s"] for r in records[1:3]] == pytest.approx([2 / 400, 3 / 400])


def test_unset_servo_leaves_the_plane_at_trim() -> None:
    records: list[dict] = []
    phys = _physics(hold_s=0.0025, record=records.append)
    for count in range(1, 20):
        phys.on_packet(_packet(count, pwm9=0))
    assert records[-1]["fin_cmd_rad"] == 0.0


def test_kinematics_are_consistent_gyro_accel_position_velocity() -> None:
    """What the EKF checks: the position integrates the velocity, the velocity the specific
    force plus gravity (rotated by the pitch), the pitch the gyro."""
    phys = _physics(hold_s=0.0025)
    dt = 1 / 400
    states = []
    for count in range(1, 1600):  # 4 s of a dive with the fin hard over, then back
        pwm = 1100 if count < 800 else 1650
        states.append(_state(phys.on_packet(_packet(count, pwm9=pwm))))
    dive = states[2:]
    worst_v = worst_p = worst_th = 0.0
    for a, b in itertools.pairwise(dive):
        w, x, y, z = a["quaternion"]
        theta = math.asin(2 * (w * y - x * z))
        w2, x2, y2, z2 = b["quaternion"]
        theta2 = math.asin(2 * (w2 * y2 - x2 * z2))
        gyro = 0.5 * (a["imu"]["gyro"][1] + b["imu"]["gyro"][1])
        worst_th = max(worst_th, abs((theta2 - theta) / dt - gyro))
        for axis in (0, 2):
            v_mean = 0.5 * (a["velocity"][axis] + b["velocity"][axis])
            worst_p = max(worst_p, abs((b["position"][axis] - a["position"][axis]) / dt - v_mean))
        # earth-frame acceleration = R(theta) * specific force + gravity
        fx, _, fz = a["imu"]["accel_body"]
        an = math.cos(theta) * fx + math.sin(theta) * fz
        ad = -math.sin(theta) * fx + math.cos(theta) * fz + GRAVITY_MPS2
        fx2, _, fz2 = b["imu"]["accel_body"]
        an2 = math.cos(theta2) * fx2 + math.sin(theta2) * fz2
        ad2 = -math.sin(theta2) * fx2 + math.cos(theta2) * fz2 + GRAVITY_MPS2
        dv_n = (b["velocity"][0] - a["velocity"][0]) / dt
        dv_d = (b["velocity"][2] - a["velocity"][2]) / dt
        worst_v = max(worst_v, abs(dv_n - 0.5 * (an + an2)), abs(dv_d - 0.5 * (ad + ad2)))
    pitch_end = math.degrees(math.asin(2 * dive[-1]["quaternion"][2] * dive[-1]["quaternion"][0]))
    assert abs(pitch_end) > 5.0  # it really pitched
    assert worst_th < 1e-3 and worst_p < 1e-3 and worst_v < 0.02, (worst_th, worst_p, worst_v)
    assert all(s["imu"]["gyro"][0] == 0.0 and s["imu"]["gyro"][2] == 0.0 for s in dive)
    assert all(s["velocity"][1] == 0.0 and s["position"][1] == 0.0 for s in dive)


def test_events_of_the_firmwares_own_sensors_are_refused_by_name() -> None:
    body = {**PAPERISH, "events": [
        {"time_s": 1.0, "kind": "sensor_dropout", "sensor": "depth", "duration_s": 1.0},
        {"time_s": 2.0, "kind": "link_loss", "duration_s": 1.0},
    ]}  # fmt: skip
    with pytest.raises(ValueError, match=r"sensor_dropout at 1 s, link_loss at 2 s"):
        _physics(body)
    with pytest.raises(ValueError, match="initial depth_m and pitch must be 0"):
        _physics({**PAPERISH, "initial": {"depth_m": 5.0}})


def test_packets_are_decoded_by_magic_and_size() -> None:
    p16 = struct.pack("<HHI16H", MAGIC_16, 400, 7, *range(1000, 1016))
    p32 = struct.pack("<HHI32H", MAGIC_32, 1200, 8, *range(1000, 1032))
    assert decode_packet(p16) == ServoPacket(400, 7, tuple(range(1000, 1016)))
    assert decode_packet(p32).pwm[31] == 1031  # type: ignore[union-attr]
    assert decode_packet(p16[:-2]) is None
    assert decode_packet(struct.pack("<HHI16H", 1234, 400, 7, *range(16))) is None
    assert decode_packet(b"{}") is None


def test_address_is_host_and_port_or_port() -> None:
    assert parse_address("9012") == ("127.0.0.1", 9012)
    assert parse_address("0.0.0.0:9002") == ("0.0.0.0", 9002)
    with pytest.raises(ValueError, match=r"\[HOST:\]PORT"):
        parse_address("localhost:x")


@pytest.mark.e2e
def test_cli_answers_every_servo_packet_over_udp_and_ends_with_the_scenario(
    tmp_path: Path,
) -> None:
    scenario = tmp_path / "short.yaml"
    scenario.write_text(yaml.safe_dump({**PAPERISH, "duration_s": 0.5}))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    truth = tmp_path / "truth.jsonl"
    argv = [*console_script("auv-sitl"), "--ardupilot-json", f"127.0.0.1:{port}",
            "--scenario", str(scenario), "--hold", "0.1", "--record", str(truth)]  # fmt: skip
    kids: list[Child]
    with children(tmp_path) as kids, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fw:
        physics = start(kids, "physics", argv, tmp_path)
        fw.bind(("127.0.0.1", 0))
        fw.settimeout(0.2)
        replies, count, deadline = [], 0, time.monotonic() + 30
        while physics.poll() is None and time.monotonic() < deadline:
            pwm = [1500] * 8 + [1900] + [0] * 7
            fw.sendto(struct.pack("<HHI16H", MAGIC_16, 400, count, *pwm), ("127.0.0.1", port))
            try:
                replies.append(json.loads(fw.recv(4096)))
                count += 1
            except TimeoutError:
                continue  # not bound yet: the firmware resends too
        assert physics.wait(10) == 0, physics.output()
    out = physics.output()
    assert "dive started at physics time 0.1" in out
    assert count >= 0.6 * 400 - 2
    assert replies[-1]["timestamp"] == pytest.approx((count - 1) / 400, abs=0.01)
    rows = [json.loads(line) for line in truth.read_text().splitlines()]
    assert rows[-1]["stats"]["sim_time_ms"] == 500
    assert rows[-2]["fin_cmd_rad"] == pytest.approx(math.radians(20.0))
    assert '"frames":' in out.split("auv-sitl stats ")[-1]


@pytest.mark.e2e
def test_cli_refuses_a_bad_address_and_a_scenario_it_cannot_fly(tmp_path: Path) -> None:
    scenario = tmp_path / "loss.yaml"
    events = [{"time_s": 1.0, "kind": "link_loss", "duration_s": 1.0}]
    scenario.write_text(yaml.safe_dump({**PAPERISH, "events": events}))
    cases = [
        (["--ardupilot-json", "127.0.0.1:x"], "expected [HOST:]PORT"),
        (["--ardupilot-json", "9002", "--scenario", str(scenario)], "link_loss at 1 s"),
    ]
    with children(tmp_path) as kids:
        for i, (args, text) in enumerate(cases):
            child = start(kids, f"cli{i}", [*console_script("auv-sitl"), *args], tmp_path)
            assert child.wait(30) == 2, child.output()
            assert text in child.output(), child.output()
