"""The ground station of a firmware run (:mod:`auv_lab.ardusub`): the pilot's connection.

A pymavlink connection on the firmware's SERIAL0 as system 255/190, read by its own
thread into :class:`FirmwareState` (the firmware's clock, version banner, STATUSTEXTs,
HEARTBEAT mode and armed flag, EKF flags, parameters, command results, and whether the
service's messages are routed here). It keeps the link alive as a ground station does:
a HEARTBEAT per second and MANUAL_CONTROL with the sticks at rest at 10 Hz (ArduSub's
pilot-input failsafe sees a pilot; the thrusters stay neutral in MANUAL). Requests
(parameters, commands) retry until answered and raise :class:`FirmwareError` naming what
was not answered.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.gcs import CONTROLLER_CHOICES
from auv_common.wire import param_id_bytes, param_id_text

GCS_ID = (255, 190)
SERVICE_ID = (1, 191)


class FirmwareError(RuntimeError):
    """The firmware run did not complete; the message says what and where to look."""


@dataclass
class FirmwareState:
    """What the ground station has heard from the firmware (written by its reader thread)."""

    time_boot_ms: int = 0
    version: str = ""
    texts: list[tuple[int, str]] = field(default_factory=list)  # (time_boot_ms, text)
    custom_mode: int | None = None
    armed: bool = False
    ekf_flags: int = 0
    params: dict[str, float] = field(default_factory=dict)
    acks: dict[int, int] = field(default_factory=dict)  # command -> result
    modes: list[tuple[int, int]] = field(default_factory=list)  # (time_boot_ms, custom_mode)
    service_seen: bool = False


class GroundStation:
    """The pilot's connection on the firmware's SERIAL0, as system 255 (a reader thread)."""

    def __init__(self, port: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:  # pymavlink prints its own retries; the error below says what failed
                with contextlib.redirect_stdout(io.StringIO()):
                    self.conn = mavutil.mavlink_connection(
                        f"tcp:127.0.0.1:{port}", source_system=GCS_ID[0],
                        source_component=GCS_ID[1], autoreconnect=False,
                    )  # fmt: skip
                break
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise FirmwareError(f"cannot connect to the firmware on TCP {port}") from exc
                time.sleep(0.2)
        self.state = FirmwareState()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with contextlib.suppress(OSError):
            self.conn.close()

    def send(self, msg: Any) -> None:
        with self._lock, contextlib.suppress(OSError):
            self.conn.mav.send(msg)

    def _run(self) -> None:
        next_hb = next_rc = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                self.send(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
                    )
                )
            if now >= next_rc:  # the sticks at rest: thrusters neutral, pilot input alive
                next_rc = now + 0.1
                self.send(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                if self._stop.wait(0.05):
                    return
                continue
            if msg is not None:
                self._on(msg)

    def _on(self, msg: Any) -> None:
        st = self.state
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == SERVICE_ID:
            st.service_seen = True
            return
        if src != (1, 1):
            return
        t = getattr(msg, "time_boot_ms", None)
        if t is not None:
            st.time_boot_ms = max(st.time_boot_ms, int(t))
        if kind == "STATUSTEXT":
            text = str(msg.text)
            st.texts.append((st.time_boot_ms, text))
            if text.startswith("ArduSub V") and not st.version:
                st.version = text
        elif kind == "HEARTBEAT":
            if st.custom_mode != msg.custom_mode:
                st.modes.append((st.time_boot_ms, int(msg.custom_mode)))
            st.custom_mode = int(msg.custom_mode)
            st.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "EKF_STATUS_REPORT":
            st.ekf_flags = int(msg.flags)
        elif kind == "PARAM_VALUE":
            st.params[param_id_text(msg.param_id)] = float(msg.param_value)
        elif kind == "COMMAND_ACK":
            st.acks[int(msg.command)] = int(msg.result)

    # ------------------------------------------------------------------ requests
    def wait(self, what: str, pred: Callable[[], bool], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                raise FirmwareError(f"firmware: {what} not within {timeout_s:.0f} s")
            time.sleep(0.02)

    def wait_time(self, time_boot_ms: int, timeout_s: float) -> None:
        """Until the firmware's clock reaches ``time_boot_ms``."""
        self.wait("firmware time", lambda: self.state.time_boot_ms >= time_boot_ms, timeout_s)

    def read_param(self, name: str, timeout_s: float = 5.0) -> float:
        self.state.params.pop(name, None)
        deadline = time.monotonic() + timeout_s
        while name not in self.state.params:
            if time.monotonic() > deadline:
                raise FirmwareError(f"firmware: no answer to PARAM_REQUEST_READ {name}")
            self.send(mavlink.MAVLink_param_request_read_message(1, 1, param_id_bytes(name), -1))
            end = time.monotonic() + 0.5
            while name not in self.state.params and time.monotonic() < end:
                time.sleep(0.01)
        return self.state.params[name]

    def set_param(
        self, name: str, value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32
    ) -> None:
        for _ in range(5):
            self.state.params.pop(name, None)
            self.send(mavlink.MAVLink_param_set_message(1, 1, param_id_bytes(name), value, ptype))
            with contextlib.suppress(FirmwareError):
                self.wait(f"PARAM_VALUE {name}", lambda: name in self.state.params, 1.0)
            if abs(self.state.params.get(name, math.nan) - value) < 1e-4:
                return
        raise FirmwareError(f"firmware: PARAM_SET {name} {value:g} not taken")

    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.state.acks.pop(command, None)
        deadline = time.monotonic() + timeout_s
        while command not in self.state.acks and time.monotonic() < deadline:
            self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))
            end = time.monotonic() + 0.5
            while command not in self.state.acks and time.monotonic() < end:
                time.sleep(0.01)
        if command not in self.state.acks:
            raise FirmwareError(f"firmware: no COMMAND_ACK for command {command}")
        return self.state.acks[command]

    def depth_target(self, depth_m: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED to the service (routed by the firmware)."""
        mask = 0xFFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
        self.send(
            mavlink.MAVLink_set_position_target_local_ned_message(
                self.state.time_boot_ms, *SERVICE_ID, mavlink.MAV_FRAME_LOCAL_NED, mask,
                0, 0, depth_m, 0, 0, 0, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip

    def engage(self, controller: str) -> None:
        """AP_CONTROLLER on the service (PARAM_SET routed by the firmware)."""
        self.send(
            mavlink.MAVLink_param_set_message(
                *SERVICE_ID, b"AP_CONTROLLER", float(CONTROLLER_CHOICES.index(controller)),
                mavlink.MAV_PARAM_TYPE_REAL32,
            )
        )  # fmt: skip
