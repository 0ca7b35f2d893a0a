"""SITL physics speed: RK4 steps per second of the REMUS plant, and the Simulation at 20 Hz frames.

The lockstep target (>= 300x real time at 20 Hz frames, physics at 200 Hz) needs
~60,000 physics steps per wall second including MAVLink overhead, so the physics
alone must be well above that. Run: ``python bench/sitl_physics.py [--quick]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import Row
from sitl.plant import Plant
from sitl.scenario import scenario_from_mapping
from sitl.simulation import Simulation
from sitl.vehicle_config import DEFAULT_VEHICLE_PATH, VehicleConfig, load_vehicle

FRAME_S = 0.05  # 20 Hz lockstep frames (docs/contracts.md section 4)


def _plant_steps_per_s(n_steps: int) -> float:
    vehicle = load_vehicle_default()
    plant = Plant(vehicle.plant)
    plant.command_fin(0.1)
    dt = 1.0 / vehicle.plant.physics_hz
    t0 = time.perf_counter()
    plant.step(dt, n_steps)
    return n_steps / (time.perf_counter() - t0)


def _frame_loop(sim_seconds: float) -> tuple[float, float]:
    """(physics steps per wall s, real-time factor) of sense/command/advance at 20 Hz frames."""
    vehicle = load_vehicle_default()
    scenario = scenario_from_mapping(
        {
            "duration_s": sim_seconds,
            "events": [
                {"time_s": 0, "kind": "depth_target", "depth_m": 10.0},
                {"time_s": 0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
            ],
        },
        "<bench>",
    )
    sim = Simulation(vehicle.plant, vehicle.sensors, scenario, seed=1)
    t0 = time.perf_counter()
    while not sim.done:
        m = sim.sense()
        pitch = m.pitch_rad if m.pitch_rad is not None else 0.0
        sim.command_fin(0.5 * pitch)
        sim.advance(FRAME_S)
        sim.take_events()
    wall = time.perf_counter() - t0
    return sim.stats["physics_steps"] / wall, sim.time_s / wall


def load_vehicle_default() -> VehicleConfig:
    """The shipped REMUS 100 vehicle file."""
    return load_vehicle(DEFAULT_VEHICLE_PATH)


def run(quick: bool = False) -> list[Row]:
    """Measure and return the figures (best of a few repeats, to damp a shared machine)."""
    n_steps = 20_000 if quick else 200_000
    sim_seconds = 50.0 if quick else 500.0
    repeats = 2 if quick else 3
    plant_rate = max(_plant_steps_per_s(n_steps) for _ in range(repeats))
    loops = [_frame_loop(sim_seconds) for _ in range(repeats)]
    loop_rate = max(r for r, _ in loops)
    rtf = max(f for _, f in loops)
    return [
        Row("sitl physics: RK4 steps/s (plant only)", plant_rate, "steps/s", ">= 60000"),
        Row("sitl physics: time per RK4 step", 1e6 / plant_rate, "us", "< 10"),
        Row("sitl physics: steps/s in 20 Hz frames (no MAVLink)", loop_rate, "steps/s", ""),
        Row("sitl physics: real-time factor, 20 Hz frames (no MAVLink)", rtf, "x", "> 300"),
    ]


def main() -> None:
    """Print the figures as a small table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps")
    args = parser.parse_args()
    for row in run(quick=args.quick):
        target = f"  (target {row.target})" if row.target else ""
        print(f"{row.name:60s} {row.value:12.1f} {row.unit}{target}")


if __name__ == "__main__":
    main()
