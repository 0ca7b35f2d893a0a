"""Lockstep speed of the whole SITL MAVLink loop: ``auv-sitl --lockstep`` against a responder.

The SITL (the installed ``auv-sitl``) and :mod:`bench.minimal_client` in another process,
which answers every SYSTEM_TIME with one MAV_CMD_DO_SET_SERVO; the real-time factor is
simulated over wall time between the first and the last frame the responder saw. Three
runs: ArduSub's default telemetry rates; the service's rates (ATTITUDE and
SCALED_PRESSURE2 at 20 Hz); the same with the responder decoding every message. The
breakdown splits a frame's wall time into the simulation alone (measured in-process
here) and the rest (MAVLink, UDP, the other process). Target: >= 300x real time at 20 Hz
frames. Figures are printed, never asserted.

Run: ``python bench/sitl_lockstep.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_lab.processes import children, free_udp_port, sitl_argv, start, wait_for
from bench import Row, minimal_client

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "config" / "scenarios" / "paper.yaml"
LISTENING = "waiting for the first message"  # what auv-sitl logs once its link is bound
FRAME_S = 0.05  # 20 Hz lockstep frames (docs/contracts.md section 4)
SERVICE_HZ = 20.0
# What the responder asks for in the "service rates" runs.
SERVICE_RATES = [
    (mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6 / SERVICE_HZ),
    (mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2, 1e6 / SERVICE_HZ),
]


def sitl_stats(output: str) -> dict[str, int]:
    """The counters ``auv-sitl`` prints on exit (``auv-sitl stats {json}``), {} if none."""
    for line in output.splitlines():
        if line.startswith("auv-sitl stats "):
            return dict(json.loads(line[len("auv-sitl stats ") :]))
    return {}


def _one_run(sim_seconds: float, service_rates: bool, full_parse: bool) -> dict[str, float]:
    """Start the SITL and a responder, wait for the scenario to end, return the figures."""
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp, children(Path(tmp)) as kids:
        duration = ("--duration", f"{sim_seconds:g}")
        # INFO: the line that says it listens (and a few scenario events during the run)
        argv = sitl_argv(port, SCENARIO, *duration, lockstep=True, log_level="INFO")
        sitl = start(kids, "sitl", argv, Path(tmp))
        # The responder sends its HEARTBEAT and rate requests once: the SITL must be bound
        # (its start-up takes seconds on a loaded machine; a fixed pause lost them there).
        if not wait_for(lambda: LISTENING in sitl.output() or sitl.poll() is not None, 60.0):
            raise RuntimeError(f"the SITL did not start listening:\n{sitl.output()}")
        rates = SERVICE_RATES if service_rates else []
        argv = minimal_client.argv(port, rates, full_parse=full_parse)
        resp = start(kids, "responder", argv, Path(tmp))
        sitl.wait(timeout_s=sim_seconds + 60.0)
        resp.wait(timeout_s=10.0)
        out: dict[str, float] = minimal_client.result(resp.output())
        stats = sitl_stats(sitl.output())
        if stats:
            out["lockstep_timeouts"] = stats["lockstep_timeouts"]
            out["msgs_per_frame"] = stats["tx_messages"] / max(1, stats["frames"])
            out["steps_per_frame"] = stats["sim_physics_steps"] / max(1, stats["frames"])
        if "frames" not in out:
            raise RuntimeError(f"no result; SITL said:\n{sitl.output()}\n{resp.output()}")
        return out


def _sim_only_us_per_frame(sim_seconds: float) -> float:
    """Wall microseconds per 20 Hz frame of the bare Simulation (sense, command, advance)."""
    from sitl.config import load_sitl_config
    from sitl.scenario import load_scenario
    from sitl.simulation import Simulation

    cfg = load_sitl_config()
    sim = Simulation(cfg.plant, cfg.sensors, load_scenario(SCENARIO), seed=0)
    n = round(sim_seconds / FRAME_S)
    t0 = time.perf_counter()
    for _ in range(n):
        sim.sense()
        sim.command_fin(0.05)
        sim.advance(FRAME_S)
    return (time.perf_counter() - t0) / n * 1e6


def run(quick: bool = False) -> list[Row]:
    """The three runs and the breakdown, as printed rows."""
    sim_seconds = 10.0 if quick else 50.0
    rows: list[Row] = []
    runs = (
        ("default rates", False, False),
        ("service rates", True, False),
        ("service rates, responder parses all", True, True),
    )
    for label, service_rates, full_parse in runs:
        r = _one_run(sim_seconds, service_rates, full_parse)
        wall = max(r["wall_s"], 1e-9)
        frames_per_s = (r["frames"] - 1) / wall
        target = "" if full_parse else ">= 300"
        rows += [
            Row(f"lockstep real-time factor ({label})", r["sim_s"] / wall, "x", target),
            Row(f"lockstep frames per second ({label})", frames_per_s, "frames/s"),
            Row(
                f"physics steps per second, full loop ({label})",
                frames_per_s * r["steps_per_frame"],
                "steps/s",
            ),
            Row(f"lockstep wall per frame ({label})", 1e6 / frames_per_s, "us"),
            Row(f"messages sent per frame, acks included ({label})", r["msgs_per_frame"], ""),
            Row(f"lockstep timeouts ({label})", r.get("lockstep_timeouts", -1), "count", "0"),
        ]
        if service_rates and not full_parse:
            sim_us = _sim_only_us_per_frame(sim_seconds)
            rows += [
                Row("  of which simulation (in-process, same frames)", sim_us, "us"),
                Row("  of which MAVLink, UDP, responder", 1e6 / frames_per_s - sim_us, "us"),
            ]
    return rows


def main() -> int:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 s of simulated time, not 50 s")
    args = parser.parse_args()
    for row in run(quick=args.quick):
        target = f"  (target {row.target})" if row.target else ""
        print(f"{row.name:55s} {row.value:12.1f} {row.unit}{target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
