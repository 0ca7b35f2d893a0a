"""End-to-end helpers: auv-sitl and autopilot processes on loopback UDP, a MAVLink router
(``tests.support.udp_relay``, as mavlink-router would sit on the vehicle computer), and
record readers."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from auv_lab.processes import children, wait_for
from tests.support.flight import Flight, finish
from tests.support.sitl_harness import final_stats as sitl_stats
from tests.support.udp_relay import UdpRelay

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "config" / "scenarios"


@pytest.fixture
def hub_factory() -> Iterator[Any]:
    """Makes routers (:class:`UdpRelay` in broadcast mode) in front of an upstream port, as
    mavlink-router would sit on the vehicle computer; closed after the test."""
    made: list[UdpRelay] = []

    def make(upstream_port: int) -> UdpRelay:
        h = UdpRelay(upstream_port, broadcast=True)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


class Loop(Flight):
    """auv-sitl and autopilot children of one test (:class:`tests.support.flight.Flight`:
    stopped by process group on the way out; ``rows()`` reads the flight record)."""


@pytest.fixture
def loop(tmp_path: Path) -> Iterator[Loop]:
    with children(tmp_path / "logs") as started:
        yield Loop(tmp_path, started)


def scenario_file(tmp: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


__all__ = ["Loop", "finish", "scenario_file", "sitl_stats", "wait_for"]


@pytest.fixture
def tools() -> Any:
    """The helper functions above (test modules cannot import conftest by name)."""
    import types

    return types.SimpleNamespace(
        sitl_stats=sitl_stats, finish=finish, scenario_file=scenario_file, scenarios=SCENARIOS
    )
