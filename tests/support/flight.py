"""Starting a flight's two processes on loopback: ``auv-sitl`` and ``autopilot run``.

The command lines come from :func:`auv_lab.processes.sitl_argv` and
:func:`~auv_lab.processes.service_argv` (imported here, also for a test that starts
a process itself, e.g. a supervisor that restarts the service). :class:`Flight` starts
them as children of a :func:`auv_lab.processes.children` list (stopped by process
group on the way out) on a free port: the SITL listens (``udpin``), the service connects
(``udpout``) to it or to a relay in front of it. The end-to-end ``Loop`` and the
reliability ``Rig`` are :class:`Flight` with their own extras.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from auv_common import record
from auv_lab.processes import LOOPBACK, Child, free_udp_port, service_argv, sitl_argv, start

HOST = LOOPBACK
#: The elevator limit of the default configuration (20 deg): what the tests' flights use.
LIMIT_RAD = math.radians(20.0)


def write_config(path: Path, config: dict[str, Any] | None) -> Path:
    """``config`` (a mapping as in an ``autopilot.yaml``) written as YAML to ``path``."""
    path.write_text(yaml.safe_dump(config or {}), encoding="utf-8")
    return path


class Flight:
    """Starts auv-sitl and ``autopilot run`` children into ``started`` (logs in ``tmp``).

    :attr:`sitl_port` is where the SITL listens; :attr:`record` the default flight
    record of the service.
    """

    def __init__(self, tmp: Path, started: list[Child], sitl_port: int | None = None) -> None:
        self.tmp = tmp
        self.started = started
        self.sitl_port = free_udp_port() if sitl_port is None else sitl_port
        self.record = tmp / "flight.jsonl"

    def sitl(
        self,
        scenario: str | Path | None = None,
        *args: str,
        lockstep: bool = True,
        name: str = "sitl",
        truth: Path | None = None,
    ) -> Child:
        """Start auv-sitl on :attr:`sitl_port` (lockstep unless told otherwise)."""
        argv = sitl_argv(self.sitl_port, scenario, *args, lockstep=lockstep, truth=truth)
        return start(self.started, name, argv, self.tmp)

    def service(
        self,
        config: dict[str, Any] | None = None,
        *,
        port: int | None = None,
        connect: str | None = None,
        clock: str = "vehicle",
        name: str = "autopilot",
        record: Path | str | None = None,
        env: dict[str, str] | None = None,
    ) -> Child:
        """Start ``autopilot run`` with ``config`` (written to ``tmp/NAME.yaml``), on
        ``connect`` (default ``udpout`` to ``port``, default :attr:`sitl_port`), recording
        to ``record`` (default :attr:`record`); ``env`` is added to the environment."""
        cfg_path = write_config(self.tmp / f"{name}.yaml", config)
        link = connect or f"udpout:{HOST}:{port or self.sitl_port}"
        argv = service_argv(
            cfg_path, link, clock=clock, record_path=self.record if record is None else record
        )
        return start(self.started, name, argv, self.tmp, extra_env=env)

    def rows(self, path: Path | None = None) -> list[dict[str, Any]]:
        """The flight record's rows (:func:`auv_common.record.read`: null numbers as NaN, a
        last line cut short skipped)."""
        return record.read(path or self.record)


def stop(child: Child, timeout_s: float = 10.0) -> int:
    """SIGTERM one child (its process group) and wait for its exit code."""
    child.signal(signal.SIGTERM)
    return child.wait(timeout_s)


def finish(sitl: Child, service: Child, timeout_s: float) -> int:
    """Wait for the SITL's scenario to end, then :func:`stop` the service; its exit code."""
    sitl.wait(timeout_s)
    return stop(service)


def service_log(child: Child) -> list[dict[str, Any]]:
    """The service's structured log lines (JSON, as stdout is not a TTY)."""
    out = []
    for line in child.output().splitlines():
        if line.startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
    return out


def service_counters(child: Child) -> dict[str, Any]:
    """The counters of the service's ``stopped`` log line (every part's stats at exit)."""
    for ev in reversed(service_log(child)):
        if ev.get("event") == "stopped":
            return ev
    raise AssertionError("no 'stopped' line from the service:\n" + child.output()[-3000:])


def out_of_limits(
    rows: Iterable[dict[str, Any]], key: str = "elevator_cmd_rad", limit_rad: float = LIMIT_RAD
) -> int:
    """How many rows have a ``key`` that is not finite or beyond +-``limit_rad`` (1e-9 rad
    of rounding allowed): commands the elevator must never be given."""
    return sum(not (math.isfinite(r[key]) and abs(r[key]) <= limit_rad + 1e-9) for r in rows)


def commands_out_of_limits(
    rows: Iterable[dict[str, Any]], truth: Iterable[dict[str, Any]] = ()
) -> int:
    """Out-of-limit elevator commands in a flight record (``elevator_cmd_rad``) plus the
    fin commands the SITL's ground truth says it was given (``fin_cmd_rad``)."""
    return out_of_limits(rows) + out_of_limits(truth, "fin_cmd_rad")


def row_summary(rows: list[dict[str, Any]], lines: int = 60) -> str:
    """About ``lines`` evenly spaced rows of a flight record, one a line (time, depth,
    pitch, elevator, mode, failsafe reason): the message of a failed assertion."""
    return "\n".join(
        f"{r['t_s']:.2f} z={r['depth_m']:.3f} th={r['pitch_rad']:.3f} "
        f"el={r['elevator_cmd_rad']:.3f} {r['mode']} {r['failsafe_reason']}"
        for r in rows[:: max(1, len(rows) // lines)]
    )
