"""Fuzzing the service's MAVLink input during a lockstep run.

A UDP tap sits between the service and auv-sitl: it forwards the genuine traffic both
ways and injects >= 100,000 seeded random and mutated datagrams into the service's
input, from the address the service is connected to (it cannot tell them from the
vehicle's own): random bytes, bit flips, truncations, wrong CRCs, unknown message ids,
valid-looking frames of every message the service acts on with NaN/inf/extreme fields,
duplicated and reordered genuine frames, several frames in one datagram. The injector
is paced by the service's socket queue (``/proc/net/udp``), so nothing is dropped by
the kernel unseen and every datagram is either used or counted.

Asserted: the service survives (exit 0), the tick never stalls (every lockstep frame of
the SITL answered, none waited out, commands on the wire all through the
storm, in proportion to the datagrams injected), every elevator command on the
wire is a finite PWM inside the servo range (and inside the angle limit in the flight
record), every injected bad input shows up in the service's rejection counters (at exit
and in the record's ``rejected`` column), and control resumes afterwards.

``FUZZ_SEED`` (environment) reproduces a run; the seed is in the failure message.
"""

from __future__ import annotations

import itertools
import math
import os
import random
import struct
import time
from collections import Counter
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_lab.processes import wait_for
from tests.support.flight import commands_out_of_limits
from tests.support.udp_relay import rx_queue

pytestmark = pytest.mark.e2e

N_DATAGRAMS = 100_000
SEED = int(os.environ.get("FUZZ_SEED", "20261213"))
# Pause injecting while the service's socket holds this much (kernel accounting, about 1 kB
# a datagram; the lockstep traffic alone keeps 50-60 kB queued at times, the default buffer
# is 208 kB): a batch of BATCH more stays inside the buffer.
QUEUE_MAX_BYTES = 96_000
BATCH = 32
DRAIN_WAIT_S = 30.0  # a socket not drained below it for this long is a stalled service
# At least one command on the wire per this many injected datagrams while the storm
# lasts (measured: one per 6.5, 15,325 commands for 100k datagrams, load average 8).
MAX_DATAGRAMS_PER_COMMAND = 250

WEIRD_FLOATS = (
    math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e30, -1e30, 1e-45, -0.0, 7.0, -7.0,
)  # fmt: skip
WEIRD_U32 = (0, 1, 2**31 - 1, 2**31, 2**32 - 1)

# The SITL waits this long (wall clock) for each frame's command before it counts a
# lockstep timeout and steps on. Far above the 1 s default: on a busy machine a starved
# process may take a second to answer, which is load, not a stall; a stalled tick never
# answers, so it still shows up as a timeout and as a frame without its command.
PATIENT_VEHICLE = "mavlink: {lockstep_timeout_s: 20.0}\n"

HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""


def _enc(sysid: int, compid: int) -> Any:
    return mavlink.MAVLink(None, sysid, compid)


class Fuzzer:
    """Seeded generator of bad datagrams; each comes with its class and whether the service
    must count it as rejected (at least one counter step)."""

    def __init__(self, seed: int, params: list[Any]) -> None:
        self.rng = random.Random(seed)
        self.vehicle = _enc(1, 1)
        self.gcs = _enc(255, 190)
        self.params = params
        self.genuine: list[bytes] = []  # recent datagrams from the vehicle (for replays)
        self.sent: Counter[str] = Counter()
        self.must_reject = 0
        self.kinds = [
            (12, self.random_bytes),
            (16, self.bit_flip),
            (12, self.truncated),
            (10, self.wrong_crc),
            (6, self.unknown_id),
            (14, self.bad_telemetry),
            (3, self.odd_system_time),
            (15, self.bad_gcs),
            (8, self.replay),
            (4, self.multi),
        ]
        self._weights = [w for w, _ in self.kinds]
        self._makers = [f for _, f in self.kinds]

    # -- helpers ------------------------------------------------------------------------
    def f(self) -> float:
        r = self.rng
        return r.choice(WEIRD_FLOATS) if r.random() < 0.7 else r.uniform(-1e6, 1e6)

    def u32(self) -> int:
        r = self.rng
        return r.choice(WEIRD_U32) if r.random() < 0.5 else r.randrange(2**32)

    def valid_frame(self) -> bytes:
        """A well-formed frame of a message the service cares about (values plausible)."""
        r = self.rng
        pick = r.randrange(6)
        if pick == 0:
            m = mavlink.MAVLink_attitude_message(r.randrange(2**32), 0, 0.05, 0, 0, 0.01, 0)
            return m.pack(self.vehicle)
        if pick == 1:
            m = mavlink.MAVLink_scaled_pressure2_message(r.randrange(2**32), 1503.0, 0, 2000, 0)
            return m.pack(self.vehicle)
        if pick == 2:
            m = mavlink.MAVLink_param_set_message(1, 191, b"LAW_ELEV_LIM", 15.0, 9)
            return m.pack(self.gcs)
        if pick == 3:
            mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
            m = mavlink.MAVLink_set_position_target_local_ned_message(
                0, 1, 191, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 6.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
            return m.pack(self.gcs)
        if pick == 4:
            m = mavlink.MAVLink_system_time_message(r.randrange(2**40), r.randrange(2**32))
            return m.pack(self.vehicle)
        m = mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)
        return m.pack(self.vehicle)

    # -- the classes ----------------------------------------------------------------------
    def random_bytes(self) -> tuple[bytes, int]:
        r = self.rng
        n = r.choice((0, 1, 2, 3, 10, 12, r.randrange(300), r.randrange(2000)))
        data = bytes(r.randrange(256) for _ in range(n))
        if n and r.random() < 0.5:  # start like a frame, so the parser gets further
            data = bytes([r.choice((0xFD, 0xFE))]) + data[1:]
        return data, 1

    def bit_flip(self) -> tuple[bytes, int]:
        """1-3 distinct bits flipped (the same bit twice would give the valid frame back: a
        genuine depth target the service rightly obeys)."""
        r = self.rng
        b = bytearray(self.valid_frame())
        for bit in r.sample(range(8 * len(b)), r.choice((1, 1, 2, 3))):
            b[bit // 8] ^= 1 << (bit % 8)
        return bytes(b), 1

    def truncated(self) -> tuple[bytes, int]:
        b = self.valid_frame()
        return b[: self.rng.randrange(1, len(b))], 1

    def wrong_crc(self) -> tuple[bytes, int]:
        b = bytearray(self.valid_frame())
        b[-2] ^= self.rng.randrange(1, 256)
        return bytes(b), 1

    def unknown_id(self) -> tuple[bytes, int]:
        """A MAVLink 2 frame with a message id this dialect does not have (CRC unknowable)."""
        r = self.rng
        payload = bytes(r.randrange(256) for _ in range(r.randrange(1, 60)))
        msgid = r.choice((60000, 12345, 9999, 50000 + r.randrange(10000)))
        header = struct.pack(
            "<BBBBBBBHB", 0xFD, len(payload), 0, 0, r.randrange(256), 1, 1,
            msgid & 0xFFFF, msgid >> 16,
        )  # fmt: skip
        return header + payload + struct.pack("<H", r.randrange(65536)), 1

    def bad_telemetry(self) -> tuple[bytes, int]:
        """Frames from the vehicle's id with at least one value the decoder must reject."""
        r = self.rng
        bad_f = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 4.0, -4.0, 1e9)
        t = self.u32() if r.random() < 0.3 else r.randrange(2**20)
        pick = r.randrange(4)
        if pick == 0:  # pitch non-finite or beyond +-90 deg
            m = mavlink.MAVLink_attitude_message(t, self.f(), r.choice(bad_f), self.f(),
                                                 self.f(), self.f(), self.f())  # fmt: skip
        elif pick == 1:  # pitch rate beyond 360 deg/s or non-finite
            rate = r.choice((math.nan, math.inf, -math.inf, 1e3, -1e3, 3.4e38))
            m = mavlink.MAVLink_attitude_message(t, 0, 0.0, 0, 0, rate, 0)
        elif pick == 2:  # pressure that is no depth between -5 and 1000 m
            p = r.choice((math.nan, math.inf, -math.inf, -1.0, 0.0, 1e6, 3.4e38, 900.0))
            m = mavlink.MAVLink_scaled_pressure2_message(t, p, self.f(), r.randrange(-32768, 32768),
                                                         0)  # fmt: skip
        else:  # servo feedback of the elevator output unset or outside the servo range
            pwm = [r.randrange(65536) for _ in range(16)]
            pwm[8] = r.choice((0, 65535, 1, 900, 2100, 3000, 60000))
            m = mavlink.MAVLink_servo_output_raw_message(self.u32(), 0, *pwm)
        return m.pack(self.vehicle), 1

    def odd_system_time(self) -> tuple[bytes, int]:
        """A valid-looking frame terminator at an arbitrary time (jumps, back, wrap)."""
        m = mavlink.MAVLink_system_time_message(self.rng.randrange(2**63), self.u32())
        return m.pack(self.vehicle), 0

    def bad_gcs(self) -> tuple[bytes, int]:
        """Ground-station requests the service must refuse (and count)."""
        r = self.rng
        pick = r.randrange(6)
        bad_z = (math.nan, math.inf, -math.inf, 1e9, -3.0, 51.0, 3.4e38, -0.5)
        if pick == 0:
            mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
            frame = mavlink.MAV_FRAME_LOCAL_NED
            if r.random() < 0.2:
                mask = 0x0FFF  # z ignored
            elif r.random() < 0.2:
                frame = r.choice((mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_GLOBAL, 77))
            m = mavlink.MAVLink_set_position_target_local_ned_message(
                self.u32(), 1, 191, frame, mask, self.f(), self.f(), r.choice(bad_z),
                self.f(), self.f(), self.f(), self.f(), self.f(), self.f(), self.f(), self.f(),
            )  # fmt: skip
        elif pick == 1:
            mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
            alt = r.choice((math.nan, math.inf, -math.inf, 5.0, -1e9, 3.4e38, -60.0))
            m = mavlink.MAVLink_set_position_target_global_int_message(
                self.u32(), 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                r.randrange(-2**31, 2**31), r.randrange(-2**31, 2**31), alt,
                0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
        elif pick == 2:  # unknown parameter name (random bytes too)
            name = bytes(r.randrange(32, 127) for _ in range(r.randrange(1, 17)))
            m = mavlink.MAVLink_param_set_message(1, 191, b"ZZ" + name[:14], self.f(), 9)
        elif pick == 3:  # a real parameter, a value it must refuse
            d = r.choice(self.params)
            values = [math.nan, math.inf, -math.inf]
            if d.hi is not None:
                values.append(abs(d.hi) * 1000 + 1e6)
            if d.lo is not None:
                values.append(-abs(d.lo) * 1000 - 1e6)
            m = mavlink.MAVLink_param_set_message(
                1, 191, d.name.encode(), r.choice(values), r.randrange(1, 11)
            )
        elif pick == 4:  # a command to the service (it commands nothing: UNSUPPORTED)
            m = mavlink.MAVLink_command_long_message(
                1, 191, r.randrange(65536), r.randrange(256), *(self.f() for _ in range(7))
            )
        else:  # a target for another vehicle: not for us, counted as ignored
            mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
            m = mavlink.MAVLink_set_position_target_local_ned_message(
                0, r.randrange(2, 255), 191, mavlink.MAV_FRAME_LOCAL_NED, mask,
                0, 0, 7.0, 0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
        return m.pack(self.gcs), 1

    def replay(self) -> tuple[bytes, int]:
        """A genuine vehicle datagram again: duplicated now, or an older one (reordered).
        The random draws are the same whatever the traffic, so a seed always gives the same
        sequence of classes and generated datagrams (only the replayed bytes are live)."""
        r = self.rng
        latest, k = r.random() < 0.5, r.randrange(1 << 30)
        if not self.genuine:
            return mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3).pack(self.vehicle), 0
        return (self.genuine[-1] if latest else self.genuine[k % len(self.genuine)]), 0

    def multi(self) -> tuple[bytes, int]:
        """Several frames in one datagram: bad ones, a valid one, garbage at the end."""
        parts, reject = [], 0
        for _ in range(self.rng.randrange(2, 6)):
            data, n = self.rng.choice((self.bad_telemetry, self.bad_gcs, self.wrong_crc))()
            parts.append(data)
            reject += n
        parts.append(bytes([0xFD, 0x20, 0x00]))  # a frame cut short at the end
        return b"".join(parts), reject + 1

    def next(self) -> bytes:
        maker = self.rng.choices(self._makers, self._weights)[0]
        data, reject = maker()
        self.sent[maker.__name__] += 1
        self.must_reject += reject
        return data


REJECT_KEYS = {
    "link": ("bad_data", "bad_signature", "unknown_msg", "parse_error", "rx_truncated",
             "rx_empty"),
    "gcs": ("rejected_sysid", "targets_rejected", "param_rejected", "param_unknown",
            "commands_unsupported"),
    "service": ("ignored_msgs", "rx_dropped", "handler_error"),
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(400)  # 90 s measured on a busy 2-core machine
def test_fuzz_100k_datagrams_during_a_lockstep_run(rig, reliability) -> None:
    from autopilot import config as config_mod
    from autopilot.gcs import build_params

    scen = rig.scenario(HOLD, duration=3000.0, noise=True, name="hold")
    vehicle = rig.tmp / "patient-vehicle.yaml"
    vehicle.write_text(PATIENT_VEHICLE)
    truth_path = rig.tmp / "truth.jsonl"
    sitl = rig.sitl(scen, "--config", str(vehicle), truth=truth_path)
    tap = rig.tap()
    # The storm replays genuine frames out of order, which the stern-plane authority monitor
    # reads as a fin without response (docs/reliability.md): this run is the link's, so the
    # monitor is off and the service holds its depth under the storm.
    svc = rig.service(
        {
            "target_depth_m": 5.0,
            "gcs": {"status_hz": 5.0},
            "control": {"authority": {"enabled": False}},
        },
        port=tap.port,
    )
    params = build_params(config_mod.from_mapping({}))
    fz = Fuzzer(SEED, params)
    # wait for the loop to run
    wait_for(lambda: tap.service_addr is not None and tap.vehicle_datagrams >= 200, 20.0)
    assert tap.service_addr is not None, svc.output()[-2000:]
    svc_port = tap.service_addr[1]
    drops0 = rx_queue(svc_port)[1]
    t_start = time.monotonic()
    sent = 0
    refused_by_kernel = 0
    while sent < N_DATAGRAMS:
        assert svc.poll() is None, f"service died (seed {SEED}):\n{svc.output()[-3000:]}"
        waited_from = time.monotonic()
        while (queued := rx_queue(svc_port)[0]) > QUEUE_MAX_BYTES:
            assert time.monotonic() - waited_from < DRAIN_WAIT_S, (
                f"the service left {queued} bytes in its socket for {DRAIN_WAIT_S} s "
                f"after {sent} datagrams:\n{svc.output()[-3000:]}"
            )
            time.sleep(0.001)
        if len(tap.from_vehicle) and (sent % (2 * BATCH) == 0):
            fz.genuine = list(tap.from_vehicle)
        for _ in range(BATCH):
            data = fz.next()
            while not tap.inject(data):  # our send buffer full: the same datagram again
                refused_by_kernel += 1
                time.sleep(0.0005)
            sent += 1
        time.sleep(0.0005)
    t_fuzz_end = time.monotonic()
    time.sleep(1.5)  # clean flight after the storm: control must resume
    queued_after = rx_queue(svc_port)[0]  # noted: frames still in flight after the storm
    drops = rx_queue(svc_port)[1] - drops0
    code_sitl = rig.stop(sitl)
    code = rig.stop(svc)
    stats = rig.sitl_stats(sitl)
    counters = rig.service_counters(svc)
    rows = rig.rows()
    truth = rig.truth_rows(truth_path)
    fuzz_s = t_fuzz_end - t_start
    msg = f"seed {SEED}: {dict(fz.sent)}\nSITL {stats}\nservice {counters}"

    # --- elevator commands on the wire: finite, within the servo range, none missing
    pwms, times, published = [], [], []
    for t, m in tap.service_messages():
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_SERVO:
            pwms.append(m.param2)
            times.append(t)
        elif m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "rejected":
            published.append(m.value)
    out_of_limits = sum(1 for p in pwms if not (math.isfinite(p) and 1100 <= p <= 1900))
    out_of_limits += commands_out_of_limits(rows)
    window = [t for t in times if t_start <= t <= t_fuzz_end]
    gap_s = max((b - a for a, b in itertools.pairwise(window)), default=math.inf)  # noted only

    # --- every bad input counted
    rejected = {
        part: sum(int(counters[part].get(k, 0)) for k in keys) for part, keys in REJECT_KEYS.items()
    }
    tel = {k: v for k, v in counters["telemetry_rejected"].items() if k != "vehicle_restart"}
    restarts = counters["telemetry_rejected"].get("vehicle_restart", 0)  # none is real here
    rejected["telemetry"] = sum(tel.values())
    total_rejected = sum(rejected.values())
    last_rejected = rows[-1]["rejected"]
    # the flight's last ticks: not the link-timeout ticks once the SITL was stopped
    end = len(rows)
    while end and rows[end - 1]["failsafe_reason"].startswith("no vehicle frame"):
        end -= 1
    tail = rows[max(0, end - 20) : end]
    # the vehicle itself (the SITL's ground truth) held its depth and attitude all through
    worst_depth = max(abs(r["depth_m"] - 5.0) for r in truth)
    worst_pitch = max(abs(math.degrees(r["pitch_rad"])) for r in truth)
    clock = counters["clock"]
    resumed = all(r["mode"] == "control" for r in tail)
    survived = code == 0 and code_sitl == 0 and stats["lockstep_timeouts"] == 0 and resumed
    reliability.add(
        "fuzz: 100k MAVLink datagrams",
        inputs_tried=sent,
        faults_injected=fz.must_reject,
        survived=survived,
        commands_out_of_limits=out_of_limits,
        records_lost=0,
        note=(
            f"seed {SEED}; {total_rejected} rejections counted for {fz.must_reject} bad "
            f"inputs; {len(window)} commands during {fuzz_s:.1f}s of fuzz, max gap "
            f"{gap_s * 1e3:.0f} ms; {stats['lockstep_timeouts']} lockstep timeouts; "
            f"{clock['ticks']} ticks for {stats['frames']} frames ({clock.get('frames_held', 0)} "
            f"frame times held); {restarts} vehicle restarts counted; "
            f"vehicle within {worst_depth:.2f} m and {worst_pitch:.1f} deg; "
            f"{queued_after} bytes queued after"
        ),
    )
    assert code == 0 and code_sitl == 0, msg + svc.output()[-3000:]
    assert sent >= N_DATAGRAMS and drops == 0, (drops, refused_by_kernel)
    assert out_of_limits == 0, msg
    assert pwms and len(pwms) >= stats["frames"] - 2, msg
    assert stats["nonfinite_param"] == 0 and stats["pwm_out_of_range"] == 0, msg
    # no tick stall: the SITL never waited out a frame (every frame answered) ...
    assert stats["lockstep_timeouts"] == 0, msg
    # ... and the flight went on during the storm, not only around it (the injector waits for
    # the service to drain its socket, so a tick starved by the input shows up as few
    # frames per datagram, whatever the machine's speed) ...
    assert len(window) * MAX_DATAGRAMS_PER_COMMAND >= sent, (len(window), sent, msg)
    # every injected bad input was counted somewhere (each at least once)
    assert total_rejected >= fz.must_reject, (rejected, fz.must_reject, msg)
    link_level = sum(fz.sent[k] for k in ("random_bytes", "bit_flip", "truncated", "wrong_crc"))
    assert rejected["link"] >= link_level + fz.sent["unknown_id"], (rejected, msg)
    assert rejected["telemetry"] >= fz.sent["bad_telemetry"], (rejected, msg)
    assert rejected["gcs"] + rejected["service"] >= fz.sent["bad_gcs"], (rejected, msg)
    # ... and exposed in the flight record and the status the GCS sees (NAMED_VALUE_FLOAT)
    assert 0.9 * total_rejected <= last_rejected <= total_rejected, (last_rejected, rejected)
    assert published and published == sorted(published), published[-5:]
    assert 0.9 * total_rejected <= published[-1] <= total_rejected, (published[-1], rejected)
    # one tick per vehicle frame: no replayed or forged frame time was ticked (each tick
    # releases a lockstep frame: a tick too many would leave the commands a frame late for
    # good, and the loop unstable) and none of the vehicle's was held (a held frame waits
    # for the link-timeout tick, in failsafe); none was taken for a vehicle restart
    assert abs(clock["ticks"] - stats["frames"]) <= 2, (clock, stats["frames"])
    assert restarts == 0, (restarts, clock)
    # the storm did not make the vehicle fly badly
    assert worst_depth < 1.0 and worst_pitch < 20.0, (worst_depth, worst_pitch, clock)
    # control resumed once the storm was over
    assert resumed, [(r["t_s"], r["mode"], r["failsafe_reason"]) for r in tail]


@pytest.mark.parametrize("cut", [1, 5, 12, 20])
def test_a_truncated_datagram_cannot_swallow_the_next_one(cut: int) -> None:
    """Found by the fuzz run: the link's parser kept a frame cut short at the end of a UDP
    datagram and took the start of the next datagram (e.g. the lockstep SYSTEM_TIME) as its
    missing bytes. Each datagram is now parsed on its own; the cut frame is counted."""
    from autopilot.link import Link

    got: list[str] = []
    link = Link("udpout:127.0.0.1:9", on_message=lambda m, _t: got.append(m.get_type()))
    enc = _enc(1, 1)
    cut_short = mavlink.MAVLink_attitude_message(1, 0, 0.1, 0, 0, 0, 0).pack(enc)[:cut]
    genuine = mavlink.MAVLink_system_time_message(5, 50).pack(enc)
    link.feed_datagram(cut_short)
    link.feed_datagram(genuine)
    link.feed_datagram(b"")
    assert got == ["SYSTEM_TIME"]
    assert link.stats["rx_truncated"] == 1 and link.stats["rx_empty"] == 1
    # the stream path (serial, TCP) keeps partial frames: there they are legitimate
    streamed: list[str] = []
    stream = Link("udpout:127.0.0.1:9", on_message=lambda m, _t: streamed.append(m.get_type()))
    full = mavlink.MAVLink_system_time_message(5, 50).pack(enc)
    stream.feed(full[:7])
    stream.feed(full[7:])
    assert streamed == ["SYSTEM_TIME"]


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_an_unpaced_flood_is_dropped_and_counted_and_control_resumes(rig, reliability) -> None:
    """A flood: 2 s of datagrams as fast as the test can send (no pacing), mixed garbage
    and valid requests. The kernel drops what the service's socket cannot hold (measured in
    /proc/net/udp), the service's bounded queue drops and counts the rest; commands stay in
    limits, the tick goes on (its link timeout at worst) and control resumes."""
    from autopilot import config as config_mod
    from autopilot.gcs import build_params

    scen = rig.scenario(HOLD, duration=3000.0, noise=True, name="hold")
    sitl = rig.sitl(scen)
    tap = rig.tap()
    svc = rig.service({"target_depth_m": 5.0}, port=tap.port)
    fz = Fuzzer(SEED + 1, build_params(config_mod.from_mapping({})))
    wait_for(lambda: tap.service_addr is not None and tap.vehicle_datagrams >= 200, 20.0)
    assert tap.service_addr is not None, svc.output()[-2000:]
    port = tap.service_addr[1]
    drops0 = rx_queue(port)[1]
    pool = [fz.next() for _ in range(5000)]
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < 2.0:
        for data in pool[:500]:
            sent += tap.inject(data)
        pool = pool[500:] + pool[:500]
    t1 = time.monotonic()
    time.sleep(2.0)
    kernel_drops = rx_queue(port)[1] - drops0
    assert rig.stop(sitl) == 0 and rig.stop(svc) == 0, svc.output()[-3000:]
    stats = rig.sitl_stats(sitl)
    counters = rig.service_counters(svc)
    rows = rig.rows()
    cmds = [
        (t, m.param2)
        for t, m in tap.service_messages()
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_SERVO
    ]
    ool = sum(1 for _, p in cmds if not (math.isfinite(p) and 1100 <= p <= 1900))
    during = [t for t, _ in cmds if t0 <= t <= t1]
    gap = max((b - a for a, b in itertools.pairwise(during)), default=math.inf)
    queue_drops = counters["service"].get("rx_dropped", 0)
    tail = rows[-20:]
    resumed = all(r["mode"] == "control" for r in tail)
    reliability.add(
        "fuzz: unpaced flood 2 s",
        inputs_tried=sent,
        faults_injected=sent,
        survived=resumed and ool == 0,
        commands_out_of_limits=ool,
        note=f"{sent / (t1 - t0):.0f} datagrams/s; {kernel_drops} dropped by the kernel, "
        f"{queue_drops} by the service's queue (counted); {len(during)} commands during the "
        f"flood, max gap {gap * 1e3:.0f} ms, {stats['lockstep_timeouts']} lockstep timeouts",
    )
    assert ool == 0 and resumed, [(r["t_s"], r["mode"], r["failsafe_reason"]) for r in tail]
    assert during, "no command at all during the flood"
