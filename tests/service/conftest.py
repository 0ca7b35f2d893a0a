"""Helpers for the service unit tests: decoded messages with source ids, a tiny controller,
and a fake vehicle/GCS peer on loopback UDP (pymavlink's own mavutil, not our link)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control.types import ControlStatus, Measurement
from tests.support.inbox import Inbox


def decoded(msg: Any, sysid: int = 1, compid: int = 1) -> Any:
    """``msg`` as if received: packed by ``sysid/compid`` and decoded (headers set)."""
    buf = msg.pack(mavlink.MAVLink(None, sysid, compid))
    return mavlink.MAVLink(None, 0, 0).decode(bytearray(buf))


@dataclass
class TinyController:
    """A proportional pitch/depth controller: enough to exercise the service, no core needed."""

    cfg: Any = None
    name: str = "asmc"
    k_rad_per_m: float = 0.05
    steps: list[tuple[Measurement, float, float]] = field(default_factory=list)
    resets: int = 0
    reconfigured: list[Any] = field(default_factory=list)
    out_rad: float | None = None  # force an output (e.g. NaN)
    fallback: bool = False

    def reset(self) -> None:
        self.resets += 1

    def reconfigure(self, cfg: Any) -> None:
        self.reconfigured.append(cfg)
        self.cfg = cfg

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        self.steps.append((meas, target_depth_m, dt_s))
        if self.out_rad is not None:
            return self.out_rad
        return max(-0.3, min(0.3, self.k_rad_per_m * (meas.depth_m - target_depth_m)))

    def status(self) -> ControlStatus:
        cmd = self.steps[-1][1] if self.steps else 0.0
        return ControlStatus(
            controller=self.name, elevator_cmd_rad=cmd, s=0.1, fallback=self.fallback
        )


class Peer:
    """A pymavlink endpoint on loopback standing in for the vehicle and a GCS."""

    def __init__(self) -> None:
        from auv_lab.processes import free_udp_port

        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.port}",
            source_system=1,
            source_component=1,
            dialect="ardupilotmega",
        )
        self.inbox = Inbox(self.conn)

    def send(self, msg: Any, sysid: int = 1, compid: int = 1) -> None:
        self.conn.mav.srcSystem, self.conn.mav.srcComponent = sysid, compid
        self.conn.mav.send(msg)

    def recv(self, kind: str | list[str], timeout_s: float = 5.0, cond: Any = None) -> Any:
        """Next message of ``kind`` (satisfying ``cond``), or None after ``timeout_s``.

        Messages of other kinds are kept (in arrival order) for later calls.
        """
        kinds = {kind} if isinstance(kind, str) else set(kind)
        return self.inbox.recv(
            lambda m: m.get_type() in kinds and (cond is None or cond(m)), timeout_s
        )

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def peer() -> Any:
    p = Peer()
    yield p
    p.close()


@pytest.fixture
def tiny() -> type[TinyController]:
    return TinyController


@pytest.fixture
def make_decoded() -> Any:
    return decoded


class ServiceThread:
    """Runs a :class:`autopilot.service.Service` in its own thread and event loop."""

    def __init__(self, cfg: Any, factory: Any, notifier: Any = None) -> None:
        import asyncio
        import threading

        from autopilot.service import Service

        self.service = Service(cfg, controller_factory=factory, notifier=notifier)
        self.loop = asyncio.new_event_loop()
        self.stop = asyncio.Event()
        self.code: int | None = None
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self) -> None:
        import asyncio

        asyncio.set_event_loop(self.loop)
        self.code = self.loop.run_until_complete(self.service.run(self.stop))
        self.loop.close()

    def __enter__(self) -> ServiceThread:
        self.thread.start()
        return self

    def call(self, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` on the service's loop and return its result."""
        import concurrent.futures

        fut: concurrent.futures.Future[Any] = concurrent.futures.Future()

        def run() -> None:
            try:
                fut.set_result(fn(*args))
            except Exception as exc:  # pragma: no cover - surfaced in the test
                fut.set_exception(exc)

        self.loop.call_soon_threadsafe(run)
        return fut.result(timeout=5)

    def shutdown(self) -> int | None:
        if self.thread.is_alive():
            self.loop.call_soon_threadsafe(self.stop.set)
            self.thread.join(timeout=10)
        return self.code

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


@pytest.fixture
def service_thread() -> Any:
    return ServiceThread


def service_config(port: int, **over: Any) -> Any:
    """A ServiceConfig talking to ``udpout:127.0.0.1:port`` with ``over`` merged in.

    The depth reference is pinned to the standard atmosphere and fresh water: the stub
    vehicles here encode depth with it and answer no parameter requests nor commands (pass
    ``telemetry={"surface_pa": None}`` to test the reference read from the vehicle)."""
    from autopilot.config import from_mapping

    data: dict[str, Any] = {
        "link": {"connect": f"udpout:127.0.0.1:{port}"},
        "telemetry": {"surface_pa": 101325.0, "spec_grav": 1.0},
        # the stub vehicles answer no commands: no COMMAND_ACK evidence expected of them
        "actuation": {"ack_timeout_ticks": 0},
    }
    for key, value in over.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    return from_mapping(data, "test")


@pytest.fixture
def make_config() -> Any:
    return service_config
