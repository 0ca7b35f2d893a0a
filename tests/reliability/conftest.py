"""Reliability figures: each test reports what it tried and what survived; the table is
printed at the end of the run (``make reliability``, and inside ``make test``).

A test takes the ``reliability`` fixture and calls ``reliability.add(...)`` with the
figures it *measured* (and asserts on them itself). The rows are also written to
``runs/reliability.json`` for the README and CI logs.
"""

from __future__ import annotations

import collections
import json
import os
import textwrap
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import pytest

from auv_common import record
from auv_lab.processes import Child, children
from tests.support.flight import Flight, service_counters, service_log, stop
from tests.support.sitl_harness import final_stats
from tests.support.udp_relay import Datagram, UdpRelay

ROOT = Path(__file__).resolve().parents[2]
_ROWS: list[Row] = []


@dataclass(frozen=True)
class Row:
    """One reliability check: what was thrown at the system and what came out."""

    check: str
    inputs_tried: int = 0
    faults_injected: int = 0
    survived: bool = False
    commands_out_of_limits: int = 0
    records_lost: int = 0
    note: str = ""


class Reliability:
    """Collector handed to tests."""

    def add(self, check: str, **figures: object) -> Row:
        row = Row(check=check, **figures)  # type: ignore[arg-type]
        _ROWS.append(row)
        return row


@pytest.fixture
def reliability() -> Reliability:
    return Reliability()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not _ROWS:
        return
    tr = terminalreporter
    tr.section("reliability summary")
    tr.write_line(
        f"{'check':<40} {'inputs':>9} {'faults':>7} {'survived':>9} "
        f"{'out-of-limit':>13} {'lost':>5}"
    )
    for r in _ROWS:
        tr.write_line(
            f"{r.check:<40} {r.inputs_tried:>9} {r.faults_injected:>7} "
            f"{'yes' if r.survived else 'NO':>9} {r.commands_out_of_limits:>13} {r.records_lost:>5}"
            + (f"  {r.note}" if r.note else "")
        )
    totals = (
        sum(r.inputs_tried for r in _ROWS),
        sum(r.faults_injected for r in _ROWS),
        sum(r.commands_out_of_limits for r in _ROWS),
        sum(r.records_lost for r in _ROWS),
    )
    tr.write_line(
        f"{'total':<40} {totals[0]:>9} {totals[1]:>7} "
        f"{sum(r.survived for r in _ROWS):>4}/{len(_ROWS):<4} {totals[2]:>13} {totals[3]:>5}"
    )
    out = ROOT / "runs" / "reliability.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps([asdict(r) for r in _ROWS], indent=2) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------------------
# Process rig for the fault/fuzz/envelope/durability tests: auv-sitl and autopilot
# children on free loopback ports, an optional UDP tap between them (sees every datagram
# on the wire and can inject its own), and readers for the flight and truth records.

os.environ.setdefault("MAVLINK20", "1")

SCENARIO_HEAD = "name: {name}\nduration_s: {duration}\nnoise: {noise}\n"


class Tap(UdpRelay):
    """The rig's relay between the service (``udpout`` to :attr:`port`, the one peer; a
    restarted service is a new one) and the SITL (listening on ``upstream_port``). Every
    datagram from the service is kept with its arrival time; :meth:`inject` sends one to
    the service from the address it is connected to, so it cannot tell it from the
    vehicle's traffic. The names below say which end is which."""

    def __init__(self, upstream_port: int, send_buffer_bytes: int = 1 << 20) -> None:
        super().__init__(upstream_port, send_buffer_bytes=send_buffer_bytes)

    @property
    def service_addr(self) -> tuple[str, int] | None:
        """The service's address (its latest, after a restart)."""
        return self.latest_peer

    @property
    def from_service(self) -> list[Datagram]:
        """Every datagram the service sent: ``(t_s, addr, data)``."""
        return self.from_peers

    @property
    def from_vehicle(self) -> collections.deque[bytes]:
        """The vehicle's last datagrams (for replays)."""
        return self.from_upstream

    @property
    def vehicle_datagrams(self) -> int:
        return self.stats["upstream_datagrams"]

    def service_messages(self) -> list[tuple[float, Any]]:
        """Every message the service sent, decoded datagram by datagram (time, message)."""
        return self.messages()


class Flown(NamedTuple):
    """What :meth:`Rig.fly` returns: the flight record, the SITL's ground truth and final
    stats, the (stopped) service and the STATUSTEXTs it sent (tapped flights only)."""

    rows: list[dict[str, Any]]
    truth: list[dict[str, Any]]
    stats: dict[str, Any]
    svc: Child
    texts: list[str]


class Rig(Flight):
    """A :class:`tests.support.flight.Flight` (auv-sitl / autopilot children, stopped by
    process group on the way out) with scenario files, taps and the record readers."""

    def __init__(self, tmp: Path, started: list[Child]) -> None:
        super().__init__(tmp, started)
        self.taps: list[Tap] = []

    def scenario(self, body: str, *, duration: float, noise: bool = True, name: str = "s") -> Path:
        path = self.tmp / f"{name}.yaml"
        head = SCENARIO_HEAD.format(name=name, duration=duration, noise=str(noise).lower())
        path.write_text(head + textwrap.dedent(body))
        return path

    def fly(
        self,
        body: str,
        duration: float,
        config: dict[str, Any],
        name: str,
        *,
        noise: bool = True,
        tap: bool = False,
    ) -> Flown:
        """One lockstep flight of scenario ``body`` to its end: the SITL recording its
        ground truth, the service (through a :meth:`tap` when ``tap``, for the
        STATUSTEXTs), stopped and asserted to exit 0; files named after ``name``."""
        scen = self.scenario(body, duration=duration, noise=noise, name=name)
        truth = self.tmp / f"truth-{name}.jsonl"
        sitl = self.sitl(scen, truth=truth, name=f"sitl-{name}")
        t = self.tap() if tap else None
        rec = self.tmp / f"flight-{name}.jsonl"
        port = None if t is None else t.port
        svc = self.service(config, record=rec, name=f"svc-{name}", port=port)
        sitl.wait(60)
        assert stop(svc) == 0, svc.output()[-3000:]
        texts = [] if t is None else [s for _, s in t.statustexts()]
        return Flown(self.rows(rec), truth_rows(truth), final_stats(sitl), svc, texts)

    def tap(self, send_buffer_bytes: int = 1 << 20) -> Tap:
        """A :class:`Tap` in front of the SITL (closed with the rig)."""
        t = Tap(self.sitl_port, send_buffer_bytes=send_buffer_bytes)
        self.taps.append(t)
        return t

    def close(self) -> None:
        for t in self.taps:
            t.close()


def truth_rows(path: Path) -> list[dict[str, Any]]:
    """SITL ground truth per physics step (the final stats line, without ``t_s``, left
    out by :func:`auv_common.record.read`)."""
    return record.read(path)


# The readers, reachable from tests as ``rig.sitl_stats(child)`` etc.
Rig.truth_rows = staticmethod(truth_rows)  # type: ignore[attr-defined]
Rig.sitl_stats = staticmethod(final_stats)  # type: ignore[attr-defined]
Rig.service_log = staticmethod(service_log)  # type: ignore[attr-defined]
Rig.service_counters = staticmethod(service_counters)  # type: ignore[attr-defined]
Rig.stop = staticmethod(stop)  # type: ignore[attr-defined]


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    with children(tmp_path / "logs") as started:
        r = Rig(tmp_path, started)
        try:
            yield r
        finally:
            r.close()
