"""Where the service's lockstep tick path spends its CPU: microseconds per tick, by stage.

The service runs in this process (config/autopilot.yaml as deployed, logging to a
discarded stream) against ``auv-sitl --lockstep`` on the ``hold`` scenario (60 s, 1200
frames; quick: 20 s). Each stage's methods are wrapped with a ``time.perf_counter_ns``
accumulator; the stages that send datagrams (receive, dispatch and clock, inside which the
lockstep tick runs; the tick, the command, the status streams) in thread CPU time, since
sending wakes the SITL, which may take this core. The whole run
is measured in thread CPU time once with the wrappers and once without. Stages (nested
ones printed indented, included in their parent): receive (parse = receive minus its
dispatch), dispatch (telemetry, the lockstep clock with the tick it runs), tick (assess,
control, command, row, record write, notify), status, "asyncio and the rest" (the thread's
CPU minus the top-level stages); totals with and without the wrappers.

Run: ``python bench/tick_stages.py [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import functools
import io
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autopilot import logs
from autopilot.config import load
from autopilot.service import Service
from autopilot.service import run as service_run
from auv_lab.processes import children, free_udp_port, udpout
from bench import Row
from bench.lockstep_vs_minimal import HOLD, SERVICE_CONFIG, _start_sitl, _write_yaml

# (stage, parent or ""), in print order.
STAGES = (
    ("receive", ""),
    ("dispatch", "receive"),
    ("telemetry", "dispatch"),
    ("clock", "dispatch"),
    ("tick", ""),
    ("assess", "tick"),
    ("control", "tick"),
    ("command", "tick"),
    ("row", "tick"),
    ("record write", "tick"),
    ("notify", "tick"),
    ("status", ""),
)


class Meter:
    """Thread CPU nanoseconds and calls, by stage."""

    def __init__(self) -> None:
        self.ns: Counter[str] = Counter()
        self.calls: Counter[str] = Counter()
        self.top_ns = 0  # time of the calls made outside any other wrapped call
        self.nested: Counter[tuple[str, str]] = Counter()  # (outer stage, stage) -> ns
        self._stack: list[str] = []

    def wrap(self, obj: Any, attr: str, stage: str, cpu: bool = False) -> None:
        """Replace ``obj.attr`` (a method) by a timed one counted under ``stage``.

        ``cpu``: thread CPU time instead of wall, for the stages that send a datagram (the
        send wakes the SITL, which may run on this core before the call returns)."""
        fn: Callable[..., Any] = getattr(obj, attr)
        clock = time.thread_time_ns if cpu else time.perf_counter_ns
        ns, calls, nested, stack = self.ns, self.calls, self.nested, self._stack

        @functools.wraps(fn)
        def timed(*args: Any, **kw: Any) -> Any:
            outer = stack[-1] if stack else ""
            stack.append(stage)
            t0 = clock()
            try:
                return fn(*args, **kw)
            finally:
                dt = clock() - t0
                stack.pop()
                ns[stage] += dt
                calls[stage] += 1
                if outer:
                    nested[outer, stage] += dt
                else:
                    self.top_ns += dt

        setattr(obj, attr, timed)


def instrument(svc: Service, meter: Meter) -> None:
    """Wrap the service's stage methods (instance attributes, so only this service)."""
    link = svc.link
    # in lockstep the tick runs inside the frame's callback, so receive, dispatch and clock
    # contain its send: thread CPU time, as for the other stages that send
    meter.wrap(link, "feed_datagram", "receive", cpu=True)
    meter.wrap(svc, "dispatch", "dispatch", cpu=True)  # in the link's callback
    # the dispatch calls handle_vehicle (handle, in revisions before it existed)
    tel_entry = "handle_vehicle" if hasattr(svc.telemetry, "handle_vehicle") else "handle"
    meter.wrap(svc.telemetry, tel_entry, "telemetry")
    meter.wrap(svc.clock, "on_frame", "clock", cpu=True)
    meter.wrap(svc, "tick", "tick", cpu=True)
    meter.wrap(svc.failsafe, "assess", "assess")
    meter.wrap(svc.failsafe, "update", "assess")
    meter.wrap(svc.controller, "step", "control")
    meter.wrap(svc.controller, "status", "control")
    pilot = getattr(svc, "pilot", svc)  # the tick's work (in the service itself before)
    meter.wrap(pilot.output, "command", "command", cpu=True)
    meter.wrap(pilot, "row" if pilot is not svc else "_row", "row")
    if svc.record is not None:
        meter.wrap(svc.record, "write", "record write")
    meter.wrap(svc.notifier, "ready", "notify")
    meter.wrap(svc.notifier, "watchdog", "notify")
    meter.wrap(svc, "_publish_internals", "status", cpu=True)
    meter.wrap(svc, "_send_heartbeat", "status", cpu=True)


def measure(tmp: Path, sim_s: float, wrapped: bool = True) -> tuple[Meter, int, float]:
    """Run the service over ``sim_s`` of lockstep; (meter, ticks, thread CPU ns of the run)."""
    port = free_udp_port()
    tmp.mkdir(parents=True, exist_ok=True)
    scenario = _write_yaml(tmp / "hold.yaml", HOLD, duration_s=sim_s)
    cfg = load(str(SERVICE_CONFIG))
    cfg = dataclasses.replace(
        cfg,
        clock="vehicle",
        link=dataclasses.replace(cfg.link, connect=udpout(port)),
        record=dataclasses.replace(cfg.record, path=str(tmp / "flight.jsonl")),
    )
    meter = Meter()
    frames = round(sim_s * cfg.tick_hz) - 1
    with children(tmp) as kids:
        _start_sitl(kids, tmp, port, scenario, lockstep=True)
        svc = Service(cfg)
        if wrapped:
            instrument(svc, meter)

        async def main() -> int:
            stop = asyncio.Event()

            def on_tick(_tick: Any, _row: Any) -> None:
                if svc.ticks >= frames:
                    stop.set()

            svc.on_tick = on_tick
            return await svc.run(stop)

        t0 = time.thread_time_ns()
        service_run(main())
        total = time.thread_time_ns() - t0
    return meter, svc.ticks, total


def run(quick: bool = False) -> list[Row]:
    """Per-tick CPU microseconds by stage (module docstring)."""
    logs.configure("info", stream=io.StringIO(), json=True)
    with tempfile.TemporaryDirectory(prefix="bench-stages-") as d:
        sim_s = 20.0 if quick else 60.0
        _, bare_ticks, bare_ns = measure(Path(d) / "bare", sim_s, wrapped=False)
        meter, ticks, total_ns = measure(Path(d) / "wrapped", sim_s)
    per = 1e-3 / max(1, ticks)
    rows = []
    depth = {"": -1}
    for stage, parent in STAGES:
        ns = meter.ns[stage]
        depth[stage] = depth[parent] + 1
        rows.append(Row("  " * depth[stage] + stage, ns * per, "us/tick"))
        if stage == "clock":
            inline_ns = meter.nested["clock", "tick"]  # the tick run inside the frame's callback
            if inline_ns:
                rows.append(Row("      of which the tick", inline_ns * per, "us/tick"))
            parse_ns = meter.ns["receive"] - meter.nested["receive", "dispatch"]
            rows.append(Row("  parse (receive - dispatch)", parse_ns * per, "us/tick"))
    rows.append(Row("asyncio and the rest", (total_ns - meter.top_ns) * per, "us/tick"))
    rows.append(Row("total (thread CPU over the run)", total_ns * per, "us/tick"))
    rows.append(Row("total without the wrappers", bare_ns * 1e-3 / max(1, bare_ticks), "us/tick"))
    rows.append(Row("ticks", float(ticks), ""))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    for row in run(args.quick):
        print(f"{row.name:36s} {row.value:9.1f} {row.unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
