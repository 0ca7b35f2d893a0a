"""The service's frame-to-command path alone: synthetic lockstep frames, no SITL process.

An in-process :class:`autopilot.service.Service` (config/autopilot.yaml as deployed, clock
``vehicle``, flight record on, JSON logs to a discarded stream, the depth reference
pinned) gets each frame (COMMAND_ACK, ATTITUDE, SCALED_PRESSURE2, SERVO_OUTPUT_RAW,
SYSTEM_TIME; a HEARTBEAT every 20 frames; values that move) straight into
``Link.feed_datagram``, then one event-loop pass. Printed (microseconds): frame to
command (callback entry to the command's ``sendto`` returning) and the whole callback,
p10 / p50 / p90, and the thread CPU per frame. With no second process to wake these move
far less with the load than the lockstep loop does. ``--baseline TREE`` (another
revision's source tree) runs the same frames through that tree's service in a child
process, alternated with this tree's.

Run: ``python bench/frame_feed.py [--quick] [--baseline TREE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

if __name__ == "__main__" and __package__ in (None, ""):  # a script: the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import Row

ROOT = Path(__file__).resolve().parents[1]
ROUNDS = 3  # alternations of (baseline, this tree) with --baseline


def _frames(n: int) -> list[bytes]:
    """``n`` lockstep frames as the SITL sends them, 20 Hz vehicle time."""
    from autopilot.link import mavlink

    veh = mavlink.MAVLink(None, 1, 1)

    def pk(msg: Any) -> bytes:
        return bytes(msg.pack(veh))

    out = []
    for k in range(1, n + 1):
        t = 50 * k
        servos = [1500] * 8 + [1500 + k % 20] + [1500] * 7
        parts = [
            pk(mavlink.MAVLink_command_ack_message(183, 0, 0, 0, 1, 191)),
            pk(mavlink.MAVLink_attitude_message(
                t, 0.0, 0.05 * math.sin(k * 0.01) + 1e-6 * (k % 7), 0.1, 0.0,
                0.01 * math.cos(k * 0.01) + 1e-7 * k, 0.0,
            )),
            pk(mavlink.MAVLink_scaled_pressure2_message(
                t, 1513.25 + 10.0 * math.sin(k * 0.003) + 1e-3 * (k % 5), 0.0, 1500, 0
            )),
            pk(mavlink.MAVLink_servo_output_raw_message(t * 1000, 0, *servos)),
            pk(mavlink.MAVLink_system_time_message(0, t)),
        ]  # fmt: skip
        if k % 20 == 0:
            parts.insert(0, pk(mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)))
        out.append(b"".join(parts))
    return out


def measure(n: int, config: str) -> dict[str, Any]:
    """Feed ``n`` frames to a fresh service of the tree on ``sys.path`` (its ``config``,
    with the changes of the module docstring); the figures."""
    import asyncio
    import dataclasses
    import io
    import socket
    import tempfile
    import time

    from autopilot import link as link_mod
    from autopilot import logs
    from autopilot.config import load
    from autopilot.service import Service
    from autopilot.service import run as service_run

    logs.configure("info", stream=io.StringIO(), json=True)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    frames = _frames(n)
    sent_at: list[float] = []
    write = link_mod.Link._write

    def timed_write(self: Any, buf: bytes) -> None:
        write(self, buf)
        sent_at.append(time.perf_counter())

    with tempfile.TemporaryDirectory(prefix="bench-feed-") as tmp:
        cfg = load(config)
        cfg = dataclasses.replace(
            cfg,
            clock="vehicle",
            link=dataclasses.replace(cfg.link, connect=f"udpout:127.0.0.1:{sink.getsockname()[1]}"),
            telemetry=dataclasses.replace(cfg.telemetry, surface_pa=101325.0, spec_grav=1.0),
            record=dataclasses.replace(cfg.record, path=f"{tmp}/flight.jsonl"),
        )

        async def main() -> tuple[Service, list[float], list[float], float]:
            svc = Service(cfg)
            await svc.link.open()
            svc.clock.on_due = svc._tick_now  # type: ignore[attr-defined]  # as the tick task
            link_mod.Link._write = timed_write  # type: ignore[method-assign]
            to_cmd, whole = [], []
            feed = svc.link.feed_datagram
            cpu0 = time.thread_time()
            for i, frame in enumerate(frames):
                before = len(sent_at)
                t0 = time.perf_counter()
                feed(frame)
                whole.append(time.perf_counter() - t0)
                if len(sent_at) > before:
                    to_cmd.append(sent_at[before] - t0)
                await asyncio.sleep(0)
                if i % 64 == 0:
                    while True:
                        try:
                            sink.recv(2048)
                        except BlockingIOError:
                            break
            cpu = time.thread_time() - cpu0
            link_mod.Link._write = write  # type: ignore[method-assign]
            if svc.record is not None:
                svc.record.close()
            return svc, to_cmd, whole, cpu

        svc, to_cmd, whole, cpu = service_run(main())
    sink.close()
    warm = n // 20  # the first frames: imports, first samples, caches
    return {
        "ticks": svc.ticks,
        "control": svc.mode == "control",
        "to_cmd_us": _quantiles(to_cmd[warm:]),
        "whole_us": _quantiles(whole[warm:]),
        "cpu_us": 1e6 * cpu / n,
    }


def _quantiles(values: list[float]) -> list[float]:
    s = sorted(values)
    return [1e6 * s[min(len(s) - 1, int(q * len(s)))] for q in (0.1, 0.5, 0.9)]


def _in_child(tree: Path, n: int) -> dict[str, Any]:
    """:func:`measure` with ``tree``'s service and config, in a child process (its own
    imports: ``tree`` first on the path, this file loaded by its path)."""
    config = str(tree / "config" / "autopilot.yaml")
    code = (
        "import importlib.util, json, sys\n"
        f"sys.path.insert(0, {str(tree)!r})\n"
        f"spec = importlib.util.spec_from_file_location('frame_feed', {__file__!r})\n"
        "mod = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(mod)\n"
        f"print(json.dumps(mod.measure({n}, {config!r})))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=True
    )
    return dict(json.loads(done.stdout.splitlines()[-1]))


def run(quick: bool = False, baseline: Path | None = None) -> list[Row]:
    """Frame to command and CPU per frame (``baseline``: alternated with another tree)."""
    n = 1000 if quick else 4000
    if baseline is None:
        return _rows("", [_in_child(ROOT, n)])
    base, this = [], []
    for _ in range(ROUNDS):
        base.append(_in_child(baseline, n))
        this.append(_in_child(ROOT, n))
    return _rows("baseline ", base) + _rows("", this)


def _rows(tag: str, runs: list[dict[str, Any]]) -> list[Row]:
    rows = []
    for i, got in enumerate(runs, 1):
        run_tag = f"{tag}run {i} " if len(runs) > 1 else tag
        if not got["control"] or got["ticks"] == 0:
            raise RuntimeError(f"{run_tag}the service did not control: {got}")
        p10, p50, p90 = got["to_cmd_us"]
        rows += [
            Row(f"{run_tag}frame to command p10", p10, "us"),
            Row(f"{run_tag}frame to command p50", p50, "us"),
            Row(f"{run_tag}frame to command p90", p90, "us"),
            Row(f"{run_tag}whole callback p50", got["whole_us"][1], "us"),
            Row(f"{run_tag}thread CPU per frame", got["cpu_us"], "us"),
        ]
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1,000 frames instead of 4,000")
    parser.add_argument("--baseline", type=Path, help="another revision's source tree")
    args = parser.parse_args()
    for row in run(args.quick, args.baseline):
        print(f"{row.name:40s} {row.value:9.1f} {row.unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
