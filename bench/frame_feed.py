"""The service's frame-to-command path alone: synthetic lockstep frames, no SITL process.

An in-process :class:`autopilot.service.Service` (config/autopilot.yaml as deployed, clock
``vehicle``, flight record on, JSON logs to a discarded stream) gets each frame
(COMMAND_ACK, ATTITUDE, SCALED_PRESSURE2, SERVO_OUTPUT_RAW, SYSTEM_TIME; a HEARTBEAT
every 20 frames; pitch and depth from the bundled REMUS plant stepped in process with
the commanded fin, the servo echo following the command, both outside the timing) straight into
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


class _Vehicle:
    """The bundled REMUS plant (sitl.plant), in process: the frames' pitch and depth answer
    the commanded fin, as the vehicle does, so the service flies ``control`` through the run
    (a plant that ignored the fin is found by the authority monitor)."""

    def __init__(self) -> None:
        from sitl.plant import Plant
        from sitl.vehicle_config import DEFAULT_VEHICLE_PATH, load_vehicle

        cfg = load_vehicle(DEFAULT_VEHICLE_PATH).plant
        self.plant = Plant(cfg)
        self.steps = max(1, round(cfg.physics_hz * 0.05))
        self.dt = 0.05 / self.steps

    def advance(self, servo9_pwm: int) -> None:
        """One 20 Hz frame with the fin at ``servo9_pwm`` (1100-1900 us = -+20 deg)."""
        self.plant.command_fin(math.radians(20.0) * (servo9_pwm - 1500) / 400.0)
        self.plant.step(self.dt, self.steps)


def _frame(k: int, servo9_pwm: int, vehicle: _Vehicle, veh: Any) -> bytes:
    """Lockstep frame ``k`` as the SITL sends it (20 Hz vehicle time): the vehicle's pitch,
    rate and depth, its servo echo showing ``servo9_pwm`` (the last commanded PWM), packed
    by ``veh`` (the vehicle's one MAVLink sender, so sequence numbers run on as on a link)."""
    from autopilot.link import mavlink

    def pk(msg: Any) -> bytes:
        return bytes(msg.pack(veh))

    t = 50 * k
    _, q, z, theta, _ = vehicle.plant.state()
    servos = [1500] * 8 + [servo9_pwm] + [1500] * 7
    parts = [
        pk(mavlink.MAVLink_command_ack_message(183, 0, 0, 0, 1, 191)),
        pk(mavlink.MAVLink_attitude_message(t, 0.0, theta, 0.1, 0.0, q, 0.0)),
        pk(mavlink.MAVLink_scaled_pressure2_message(
            t, (101325.0 + 9806.65 * z) / 100.0, 0.0, 1500, 0
        )),
        pk(mavlink.MAVLink_servo_output_raw_message(t * 1000, 0, *servos)),
        pk(mavlink.MAVLink_system_time_message(0, t)),
    ]  # fmt: skip
    if k % 20 == 0:
        parts.insert(0, pk(mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)))
    return b"".join(parts)


def _commanded_pwm(sent: list[bytes], last: int) -> int:
    """The elevator PWM of the last DO_SET_SERVO in ``sent`` (else ``last``)."""
    from autopilot.link import mavlink

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for buf in sent:
        for msg in parser.parse_buffer(buf) or []:
            if msg.get_type() == "COMMAND_LONG" and msg.command == 183:
                last = int(msg.param2)
    return last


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
    sent_at: list[float] = []
    sent: list[bytes] = []
    write = link_mod.Link._write

    def timed_write(self: Any, buf: bytes) -> None:
        write(self, buf)
        sent_at.append(time.perf_counter())
        sent.append(buf)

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
            svc.clock.start_gate = None  # no tick task to open it; the depth reference is set
            link_mod.Link._write = timed_write  # type: ignore[method-assign]
            to_cmd, whole = [], []
            feed = svc.link.feed_datagram
            pwm = 1500
            cpu = 0.0
            vehicle = _Vehicle()
            veh = link_mod.mavlink.MAVLink(None, 1, 1)  # one sender: sequence numbers run on
            for i in range(1, n + 1):
                frame = _frame(i, pwm, vehicle, veh)  # built outside the timed part
                before = len(sent_at)
                cpu0 = time.thread_time()
                t0 = time.perf_counter()
                feed(frame)
                whole.append(time.perf_counter() - t0)
                if len(sent_at) > before:
                    to_cmd.append(sent_at[before] - t0)
                await asyncio.sleep(0)
                cpu += time.thread_time() - cpu0
                pwm = _commanded_pwm(sent, pwm)
                sent.clear()
                vehicle.advance(pwm)
                if i % 64 == 0:
                    while True:
                        try:
                            sink.recv(2048)
                        except BlockingIOError:
                            break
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
        "mode": str(svc.mode),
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
