"""The bundled REMUS 100 as the physics of an ArduPilot SITL (its JSON physics interface).

ArduPilot's SITL (``ardusub --model JSON:ADDR``) runs the real flight-controller firmware
and leaves the vehicle's physics to an external process: each physics frame the firmware
sends one binary servo packet over UDP and waits for one JSON line of state back
(lockstep). Here one physics step of ``1/frame_rate`` is taken per new ``frame_count`` (a
resent frame gets the same state) on the vertical-plane
:class:`~sitl.simulation.Simulation`; the stern plane follows output ``servo`` through the
vehicle's PWM map; the attitude is a pitch about a fixed heading, with a gyro, velocity and
specific force consistent with it, as the firmware's EKF needs. Until the dive starts
(``hold_s``, or SIGUSR1) the vehicle cruises level at the surface while the firmware
calibrates. Events that act on the firmware's own sensors or link cannot act here, so such
a scenario is refused (:func:`unsupported_events`). The packet and line formats, the hold
and the frames: docs/sitl-ardusub.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import select
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from auv_common.pwm import PwmMap
from sitl.config import SitlConfig
from sitl.plant import derivatives
from sitl.scenario import Scenario
from sitl.simulation import Simulation

log = logging.getLogger("sitl.ardupilot_json")

DEFAULT_PORT = 9002
MAGIC_16 = 18458
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PWM = {MAGIC_16: struct.Struct("<16H"), MAGIC_32: struct.Struct("<32H")}
GRAVITY_MPS2 = 9.80665
# Events the firmware's own simulated sensors and links would have to carry out.
FIRMWARE_EVENTS = frozenset({"sensor_dropout", "sensor_freeze", "sensor_glitch", "link_loss"})
DIVE_TEXT = "auv-sitl: dive started at physics time"


def unsupported_events(scenario: Scenario) -> list[str]:
    """The scenario's events this physics cannot act on (``kind at t s``), empty when none."""
    return [f"{e.kind} at {e.time_s:g} s" for e in scenario.events if e.kind in FIRMWARE_EVENTS]


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1. ValueError names the fault."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "127.0.0.1", text
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ValueError(f"--ardupilot-json {text!r}: expected [HOST:]PORT with PORT 1-65535")
    return host or "127.0.0.1", int(port_text)


@dataclass(frozen=True)
class ServoPacket:
    """One decoded servo packet of the firmware."""

    frame_rate_hz: int
    frame_count: int
    pwm: tuple[int, ...]


def decode_packet(data: bytes) -> ServoPacket | None:
    """A servo packet, or None for anything that is not one (wrong size or magic)."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    layout = _PWM.get(magic)
    if layout is None or len(data) != _HEADER.size + layout.size:
        return None
    return ServoPacket(rate, count, layout.unpack_from(data, _HEADER.size))


@dataclass(frozen=True)
class Kinematics:
    """What the firmware is told: NED position and velocity over ground, pitch, body rates
    and the specific force in the body frame (FRD)."""

    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    pitch_rad: float
    gyro_radps: tuple[float, float, float]
    accel_body_mps2: tuple[float, float, float]


def vertical_plane_kinematics(
    x_m: float,
    z_m: float,
    theta: float,
    w: float,
    q: float,
    u: float,
    cx: float,
    cz: float,
    w_dot: float,
    q_dot: float,
    heading_rad: float,
) -> Kinematics:
    """Kinematics of the vertical-plane state (x along track, z down, theta nose-up, heave w
    and pitch rate q relative to the water, surge u held, currents cx / cz), heading fixed.

    Over ground: ``x_dot = u cos th + w sin th + cx``, ``z_dot = w cos th - u sin th + cz``;
    their derivatives (u and the currents constant) are the acceleration; the accelerometer
    measures it minus gravity, rotated into the body frame by the pitch.
    """
    s, c = math.sin(theta), math.cos(theta)
    x_dot = u * c + w * s + cx
    z_dot = w * c - u * s + cz
    x_ddot = w_dot * s + (w * c - u * s) * q
    z_ddot = w_dot * c - (w * s + u * c) * q
    f_fwd, f_down = x_ddot, z_ddot - GRAVITY_MPS2  # specific force, level frame
    ch, sh = math.cos(heading_rad), math.sin(heading_rad)
    return Kinematics(
        position_m=(x_m * ch, x_m * sh, z_m),
        velocity_mps=(x_dot * ch, x_dot * sh, z_dot),
        pitch_rad=theta,
        gyro_radps=(0.0, q, 0.0),
        accel_body_mps2=(c * f_fwd - s * f_down, 0.0, s * f_fwd + c * f_down),
    )


def pitch_heading_quaternion(pitch_rad: float, heading_rad: float) -> tuple[float, ...]:
    """[w, x, y, z] of the body attitude with roll 0 (ZYX Euler: heading, then pitch)."""
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(heading_rad / 2), math.sin(heading_rad / 2)
    return (cp * cy, -sp * sy, sp * cy, cp * sy)


def json_reply(t_s: float, k: Kinematics, heading_rad: float) -> bytes:
    """The JSON line the firmware reads (no spaces: its parser wants ``"key":value``)."""
    qw, qx, qy, qz = pitch_heading_quaternion(k.pitch_rad, heading_rad)
    g, a, p, v = k.gyro_radps, k.accel_body_mps2, k.position_m, k.velocity_mps
    return (
        f'{{"timestamp":{t_s:.9f},"imu":{{"gyro":[{g[0]:.7g},{g[1]:.7g},{g[2]:.7g}],'
        f'"accel_body":[{a[0]:.7g},{a[1]:.7g},{a[2]:.7g}]}},'
        f'"position":[{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}],'
        f'"quaternion":[{qw:.9f},{qx:.9f},{qy:.9f},{qz:.9f}],'
        f'"velocity":[{v[0]:.6f},{v[1]:.6f},{v[2]:.6f}]}}\n'
    ).encode("ascii")


class JsonPhysics:
    """The vehicle behind the servo packets: hold at the surface, then the scenario.

    Pure (no I/O, no clock): :meth:`on_packet` takes one packet and returns the reply.
    """

    def __init__(
        self,
        cfg: SitlConfig,
        scenario: Scenario,
        *,
        seed: int,
        servo: int,
        hold_s: float,
        heading_rad: float = 0.0,
        record: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        problems = unsupported_events(scenario)
        if problems:
            raise ValueError(
                "scenario events the flight controller's own sensors and link would have to "
                "carry out cannot act through the JSON physics: " + ", ".join(problems)
            )
        if scenario.initial.depth_m not in (None, 0.0) or scenario.initial.pitch_rad not in (
            None,
            0.0,
        ):
            raise ValueError(
                "the JSON physics starts the dive level at the surface (the firmware "
                "calibrates its depth there): the scenario's initial depth_m and pitch must "
                "be 0 or absent"
            )
        self.cfg = cfg
        self.scenario = scenario
        self.seed = seed
        self.servo_index = servo - 1
        self.hold_s = hold_s
        self.heading_rad = heading_rad
        self.pwm: PwmMap = cfg.mavlink.pwm
        self.record = record
        self.sim: Simulation | None = None
        self.dive_requested = False
        self.dive_time_s: float | None = None  # physics time of the dive start
        self.t_s = 0.0  # physics time (the firmware's clock)
        self._x_hold_m = 0.0
        self._last_count: int | None = None
        self._last_pwm = 0
        self._reply = b""
        speed = scenario.initial.speed_mps
        self._cruise_mps = cfg.plant.speed_mps if speed is None else speed
        self.stats: dict[str, int] = {
            "frames": 0,
            "frames_resent": 0,
            "frames_back": 0,
            "rate_changes": 0,
            "fin_commands": 0,
        }
        self._rate = 0

    @property
    def diving(self) -> bool:
        return self.sim is not None

    @property
    def done(self) -> bool:
        return self.sim is not None and self.sim.done

    def start_dive(self) -> None:
        """Start the dive at the next frame (SIGUSR1; safe from a signal handler)."""
        self.dive_requested = True

    def on_packet(self, pkt: ServoPacket) -> bytes:
        """Advance one frame for a new ``frame_count`` and return the reply line."""
        last = self._last_count
        if (last is not None and pkt.frame_count == last) or self.done:
            self.stats["frames_resent"] += 1
            return self._reply
        if last is not None and pkt.frame_count < last:
            self.stats["frames_back"] += 1  # a restarted firmware: the clock goes on here
        self._last_count = pkt.frame_count
        if pkt.frame_rate_hz != self._rate:
            self._rate = pkt.frame_rate_hz
            self.stats["rate_changes"] += 1
        dt = 1.0 / max(1, pkt.frame_rate_hz)
        if last is not None:
            self._step(dt, pkt)
        self.stats["frames"] += 1
        self._reply = json_reply(self.t_s, self.kinematics(), self.heading_rad)
        return self._reply

    def _step(self, dt: float, pkt: ServoPacket) -> None:
        self.t_s += dt
        sim = self.sim
        if sim is None:
            self._x_hold_m += self._cruise_mps * dt
            if self.dive_requested or self.t_s >= self.hold_s:
                self._begin(pkt.frame_rate_hz)
            return
        if self.servo_index < len(pkt.pwm):
            pwm = pkt.pwm[self.servo_index]
            if pwm and pwm != self._last_pwm:
                self._last_pwm = pwm
                sim.command_fin(self.pwm.pwm_to_angle(pwm))
                self.stats["fin_commands"] += 1
        sim.advance(dt, self.record)

    def _begin(self, rate_hz: int) -> None:
        """The dive: a simulation whose physics step is the firmware's frame."""
        plant = dataclasses.replace(self.cfg.plant, physics_hz=float(rate_hz))
        self.sim = Simulation(plant, self.cfg.sensors, self.scenario, seed=self.seed)
        self._x0_m = self._x_hold_m
        self.dive_time_s = self.t_s
        print(f"{DIVE_TEXT} {self.t_s:.4f} s ({rate_hz} Hz frames)", flush=True)
        log.info("dive started at physics time %.4f s", self.t_s)

    def kinematics(self) -> Kinematics:
        sim = self.sim
        if sim is None:
            u = self._cruise_mps
            return vertical_plane_kinematics(
                self._x_hold_m, 0.0, 0.0, 0.0, 0.0, u, 0.0, 0.0, 0.0, 0.0, self.heading_rad
            )
        t = sim.truth()
        k = sim.coefficients
        w, q, theta = t["heave_mps"], t["pitch_rate_radps"], t["pitch_rad"]
        w_dot, q_dot, _, _, _ = derivatives(k, w, q, t["depth_m"], theta, t["fin_rad"])
        return vertical_plane_kinematics(
            self._x0_m + t["x_m"], t["depth_m"], theta, w, q, k.u_mps,
            k.cx_mps, k.cz_mps, float(w_dot), float(q_dot), self.heading_rad,
        )  # fmt: skip

    def final_stats(self) -> dict[str, int]:
        out = dict(self.stats)
        if self.sim is not None:
            for k, v in self.sim.stats.items():
                out[f"sim_{k}"] = v
            out["sim_time_ms"] = round(self.sim.time_s * 1000.0)
        return out


class JsonServer:
    """The UDP side: answer every servo packet of the firmware with one JSON line."""

    def __init__(self, physics: JsonPhysics, host: str, port: int) -> None:
        self.physics = physics
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self._stop = False
        self.bad_packets = 0

    def request_stop(self) -> None:
        self._stop = True

    def run(self, duration_s: float | None = None) -> dict[str, int]:
        """Serve until the scenario (or ``duration_s`` of scenario time) ends or a stop."""
        sock, phys = self.sock, self.physics
        sock.setblocking(False)
        waited = time.monotonic()
        while not self._stop:
            try:
                ready, _, _ = select.select([sock], [], [], 0.5)
            except InterruptedError:  # pragma: no cover - PEP 475 retries
                continue
            if not ready:
                if phys.stats["frames"] and time.monotonic() - waited > 5.0:
                    log.warning("no servo packet from the firmware for 5 s")
                    waited = time.monotonic()
                continue
            while True:
                try:
                    data, addr = sock.recvfrom(2048)
                except BlockingIOError:
                    break
                pkt = decode_packet(data)
                if pkt is None:
                    self.bad_packets += 1
                    continue
                with contextlib.suppress(OSError):
                    sock.sendto(phys.on_packet(pkt), addr)
                if self._finished(duration_s):
                    break
            waited = time.monotonic()
            if self._finished(duration_s):
                break
        out = phys.final_stats()
        out["bad_packets"] = self.bad_packets
        return out

    def _finished(self, duration_s: float | None) -> bool:
        sim = self.physics.sim
        if sim is None:
            return False
        return sim.done or (duration_s is not None and sim.time_s >= duration_s - 1e-9)

    def close(self) -> None:
        self.sock.close()


def serve(
    cfg: SitlConfig,
    scenario: Scenario,
    address: str,
    *,
    seed: int,
    servo: int,
    hold_s: float,
    duration_s: float | None,
    record: Callable[[dict[str, Any]], None] | None,
    on_server: Callable[[JsonServer], None],
) -> dict[str, int]:
    """Bind ``[HOST:]PORT`` and serve the firmware; raises ValueError / OSError naming the
    fault. ``on_server`` gets the server before it runs (the CLI's signal handlers)."""
    host, port = parse_address(address)
    physics = JsonPhysics(cfg, scenario, seed=seed, servo=servo, hold_s=hold_s, record=record)
    server = JsonServer(physics, host, port)
    on_server(server)
    log.info(
        "JSON physics on %s:%d, elevator on servo %d, hold %g s at the surface; scenario %r",
        host, port, servo, hold_s, scenario.name,
    )  # fmt: skip
    try:
        return server.run(duration_s)
    finally:
        server.close()
        sys.stdout.flush()
