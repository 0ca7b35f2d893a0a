"""Service tick timing against auv-sitl: real time at 50 Hz, and lockstep reaction time.

Real time (60 s, quick: 10 s): auv-sitl streams ATTITUDE/SCALED_PRESSURE2/SERVO_OUTPUT_RAW
at 50 Hz on its wall clock; the service (in this process, as deployed: record on) ticks at
50 Hz on absolute deadlines. Printed: tick lateness p50/p99/max (start minus deadline),
missed ticks and overruns, tick work (start to command sent), and telemetry-arrival-to-
command-sent latency (age of the newest ATTITUDE when the command leaves; with two
unsynchronised 50 Hz clocks this includes the phase between them, 0..20 ms).

Lockstep (20 Hz frames, 2000 frames; quick: 400): frame terminator (SYSTEM_TIME) arrival
to elevator command sent: the service's pure reaction time, and frames per wall second.

Targets: p99 lateness <= 1 ms, no missed ticks. Run: ``python bench/service_tick.py [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import tempfile
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autopilot import logs
from autopilot.config import from_mapping
from autopilot.service import Service
from autopilot.service import run as service_run
from auv_lab.processes import Child, children, free_udp_port, sitl_argv, start, udpout
from bench import Row


def _pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))]


def _scenario(tmp: Path, duration_s: float) -> Path:
    path = tmp / "bench.yaml"
    path.write_text(
        f"name: bench\nduration_s: {duration_s}\nnoise: true\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\n"
        "events:\n  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}\n"
        "  - {time_s: 5.0, kind: depth_target, depth_m: 8.0}\n"
    )
    return path


def _start_sitl(
    started: list[Child], tmp: Path, name: str, port: int, duration_s: float, lockstep: bool
) -> Child:
    """auv-sitl on ``port`` flying the bench scenario for ``duration_s`` (warnings only)."""
    argv = sitl_argv(port, _scenario(tmp, duration_s), lockstep=lockstep, log_level="WARNING")
    return start(started, name, argv, tmp / "logs")


async def _serve(service: Service, until_s: float | None, frames: int | None) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    if until_s is not None:
        loop.call_later(until_s, stop.set)
    if frames is not None:

        def on_tick(tick, row) -> None:
            if service.ticks >= frames:
                stop.set()

        service.on_tick = on_tick
    return await service.run(stop)


def _run_service(tmp: Path, port: int, clock: str, tick_hz: float, **kw: float | int) -> Service:
    cfg = from_mapping(
        {
            "tick_hz": tick_hz,
            "clock": clock,
            "target_depth_m": 5.0,
            "link": {"connect": udpout(port)},
            "telemetry": {"attitude_hz": 50.0, "depth_hz": 50.0, "servo_hz": 50.0},
            "record": {"path": str(tmp / f"{clock}.jsonl")},
            "log_level": "error",
        },
        "bench",
    )
    service = Service(cfg)
    service.keep_latencies = True
    service_run(_serve(service, kw.get("until_s"), kw.get("frames")))  # type: ignore[arg-type]
    return service


def realtime(tmp: Path, duration_s: float) -> list[Row]:
    port = free_udp_port()
    with children(tmp / "logs") as started:
        _start_sitl(started, tmp, "sitl-rt", port, duration_s + 5.0, lockstep=False)
        svc = _run_service(tmp, port, "wall", 50.0, until_s=duration_s)
    from auv_common.record import read

    rows = read(str(tmp / "wall.jsonl"))
    warm = [r for r in rows if r["t_s"] >= 1.0]  # skip start-up (imports, first telemetry)
    late_ms = [r["lateness_s"] * 1e3 for r in warm]
    age_ms = [x * 1e3 for x in svc.latencies_s[len(svc.latencies_s) - len(warm) :]]
    work_ms = [x * 1e3 for x in svc.work_s[len(svc.work_s) - len(warm) :]]
    st = svc.clock.stats
    tag = f"rt50 {duration_s:g}s"
    return [
        Row(f"{tag} ticks", float(len(warm)), "ticks"),
        Row(f"{tag} tick lateness p50", _pct(late_ms, 50), "ms"),
        Row(f"{tag} tick lateness p99", _pct(late_ms, 99), "ms", "<= 1 ms"),
        Row(f"{tag} tick lateness max", max(late_ms, default=math.nan), "ms"),
        Row(f"{tag} missed ticks", float(st["missed_ticks"]), "ticks", "0"),
        Row(f"{tag} overruns", float(st["overruns"]), "ticks"),
        Row(f"{tag} tick work p50", _pct(work_ms, 50), "ms"),
        Row(f"{tag} tick work p99", _pct(work_ms, 99), "ms"),
        Row(f"{tag} telemetry->command p50", _pct(age_ms, 50), "ms"),
        Row(f"{tag} telemetry->command p99", _pct(age_ms, 99), "ms"),
        Row(f"{tag} ticks in failsafe", float(sum(r["mode"] == "failsafe" for r in warm)), "ticks"),
    ]


def lockstep(tmp: Path, frames: int) -> list[Row]:
    import time

    port = free_udp_port()
    with children(tmp / "logs") as started:
        _start_sitl(started, tmp, "sitl-ls", port, frames / 20.0 + 10.0, lockstep=True)
        t0 = time.perf_counter()
        svc = _run_service(tmp, port, "vehicle", 20.0, frames=frames)
        wall = time.perf_counter() - t0
    from auv_common.record import read

    rows = read(str(tmp / "vehicle.jsonl"))
    react_ms = [r["lateness_s"] * 1e3 + w * 1e3 for r, w in zip(rows, svc.work_s, strict=False)]
    return [
        Row(f"lockstep20 {frames} frames per wall s", svc.ticks / wall, "frames/s"),
        Row("lockstep20 frame->command p50", _pct(react_ms, 50), "ms"),
        Row("lockstep20 frame->command p99", _pct(react_ms, 99), "ms"),
    ]


def run(quick: bool = False) -> list[Row]:
    """Real-time 50 Hz run (60 s, quick 10 s) and a lockstep reaction-time run."""
    logs.configure("error", stream=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="bench-service-") as d:
        tmp = Path(d)
        out = realtime(tmp, 10.0 if quick else 60.0)
        out += lockstep(tmp, 400 if quick else 2000)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    for row in run(args.quick):
        target = f"  (target {row.target})" if row.target else ""
        print(f"{row.name:45s} {row.value:12.3f} {row.unit}{target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
