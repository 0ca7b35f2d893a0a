"""Helpers to drive a running ``auv-sitl`` over loopback UDP (tests, tools, benchmarks).

:class:`Client` is a deliberately independent MAVLink peer: it packs with
pymavlink's own ``msg.pack()`` and parses every datagram with ``parse_buffer``,
so tests check the SITL's wire format against pymavlink, not against the SITL's
fast encoder. :func:`start_sitl` starts the installed console script in its own
process group on a free port (stopped by :func:`auv_lab.processes.children`).
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_lab.processes import Child, free_udp_port, start
from sitl.config import DEFAULT_CONFIG_PATH
from tests.support.flight import sitl_argv

STATS_PREFIX = "auv-sitl stats "


def write_config(path: Path, mavlink_overrides: dict[str, Any] | None = None) -> Path:
    """A copy of the default vehicle file with some ``mavlink:`` keys replaced."""
    data = yaml.safe_load(Path(DEFAULT_CONFIG_PATH).read_text(encoding="utf-8"))
    data.setdefault("mavlink", {}).update(mavlink_overrides or {})
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def write_scenario(path: Path, body: dict[str, Any]) -> Path:
    """Write a scenario YAML file (a mapping as in config/scenarios/*.yaml)."""
    path.write_text(yaml.safe_dump(body), encoding="utf-8")
    return path


def start_sitl(
    kids: list[Child], log_dir: Path, args: Sequence[str] = (), name: str = "sitl"
) -> tuple[Child, int]:
    """Start ``auv-sitl ARGS --listen udpin:127.0.0.1:<free port>``; returns (child, port)."""
    port = free_udp_port()
    return start(kids, name, sitl_argv(port, None, *args), log_dir), port


def output(child: Child) -> str:
    """Everything ``child`` printed, also after it was stopped (its log file)."""
    return child.log_path.read_text(encoding="utf-8", errors="replace")


def final_stats(child: Child) -> dict[str, Any]:
    """The last ``auv-sitl stats {...}`` line a stopped SITL printed."""
    text = output(child)
    for line in reversed(text.splitlines()):
        if line.startswith(STATS_PREFIX):
            return dict(json.loads(line[len(STATS_PREFIX) :]))
    raise AssertionError(f"no stats line in the SITL output:\n{text[-3000:]}")


class Client:
    """A MAVLink peer of the SITL on loopback: send as any system id, collect what comes back."""

    def __init__(self, port: int, sysid: int = 1, compid: int = 191) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sysid, self.compid = sysid, compid
        self._senders: dict[tuple[int, int], Any] = {}
        self.parser = mavlink.MAVLink(None, sysid, compid)
        self.parser.robust_parsing = True
        self._unread: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- sending -----------------------------------------------------------------------
    def send(self, msg: Any, sysid: int | None = None, compid: int | None = None) -> None:
        """Pack ``msg`` with pymavlink as (sysid, compid) (default: the client's) and send it."""
        key = (self.sysid if sysid is None else sysid, self.compid if compid is None else compid)
        mav = self._senders.get(key)
        if mav is None:
            mav = self._senders[key] = mavlink.MAVLink(None, *key)
        self.sock.sendto(msg.pack(mav), self.addr)
        mav.seq = (mav.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self.send(
            mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3)
        )

    def command_long(self, command: int, *params: float, sysid: int | None = None) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p), sysid=sysid)

    def set_servo(self, pwm_us: float, servo: float = 9) -> None:
        self.command_long(mavlink.MAV_CMD_DO_SET_SERVO, servo, pwm_us)

    def set_actuator(self, value: float, set_index: float = 0) -> None:
        nan = float("nan")
        self.command_long(
            mavlink.MAV_CMD_DO_SET_ACTUATOR, value, nan, nan, nan, nan, nan, set_index
        )

    def rc_override(self, chan9_us: int, sysid: int = 255, compid: int = 190) -> None:
        """RC_CHANNELS_OVERRIDE with channel 9 set (1-8 ignored: 65535, 10-18 ignored: 0)."""
        chans = [65535] * 8 + [chan9_us] + [0] * 9
        self.send(mavlink.MAVLink_rc_channels_override_message(1, 1, *chans), sysid, compid)

    def set_interval(self, msg_id: int, interval_us: float) -> None:
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    # -- receiving ---------------------------------------------------------------------
    def recv(self, timeout_s: float) -> list[Any]:
        """Messages put back by :meth:`unread`, else those of the next datagram ([] on timeout)."""
        if self._unread:
            out, self._unread = self._unread, []
            return out
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data = self.sock.recv(65535)
        except TimeoutError:
            return []
        return list(self.parser.parse_buffer(data) or [])

    def unread(self, msgs: list[Any]) -> None:
        """Put messages back so the next :meth:`recv` returns them first."""
        self._unread = [*msgs, *self._unread]

    def collect(self, duration_s: float) -> list[tuple[float, Any]]:
        """(wall arrival time, message) of everything received during ``duration_s``."""
        out: list[tuple[float, Any]] = []
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            for m in self.recv(left):
                out.append((time.monotonic(), m))
        return out

    def collect_until(
        self, done: Callable[[list[Any]], bool], timeout_s: float = 10.0
    ) -> list[tuple[float, Any]]:
        """(wall arrival time, message) of everything received until ``done(messages)``
        holds, or ``timeout_s`` passed (a hang, not a slow machine: a busy one only takes
        longer to get there)."""
        out: list[tuple[float, Any]] = []
        end = time.monotonic() + timeout_s
        while not done([m for _, m in out]) and (left := end - time.monotonic()) > 0:
            for m in self.recv(min(left, 0.05)):
                out.append((time.monotonic(), m))
        return out

    def wait_for(
        self, mtype: str, timeout_s: float, cond: Callable[[Any], bool] | None = None
    ) -> Any | None:
        """The first ``mtype`` message (satisfying ``cond``) within ``timeout_s``, else None."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            got = self.recv(left)
            for i, m in enumerate(got):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    self.unread(got[i + 1 :])
                    return m
        return None

    def connect(self, timeout_s: float = 10.0) -> Any:
        """Heartbeat until the SITL answers (it may still be starting); returns its 1st message."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.heartbeat()
            got = self.recv(0.2)
            if got:
                self.unread(got)
                return got[0]
        raise AssertionError("the SITL did not answer")

    def frame(self, timeout_s: float = 5.0) -> list[Any]:
        """Lockstep: every message up to and including the next SYSTEM_TIME."""
        out: list[Any] = []
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            got = self.recv(left)
            for i, m in enumerate(got):
                out.append(m)
                if m.get_type() == "SYSTEM_TIME":
                    self.unread(got[i + 1 :])
                    return out
        raise AssertionError(f"no SYSTEM_TIME within {timeout_s} s (got {out})")
