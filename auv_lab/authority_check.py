"""False ``lost`` alarms of the authority monitor over healthy plants of the Monte Carlo family.

Not a test (500 plants take a few minutes): it prints the count and each alarm (plant,
speed, time), for docs/authority.md. The plants are the test's draw
(``draw_variation`` from ``random.Random(seed)``: coefficients +-40 %, net buoyancy +-5 N,
speed 1-2 m/s) on the paper scenario, asmc (or ``--controller smc``) at 20 Hz, case ``i``
with noise seed ``100 + i`` (the first 100 are ``tests/control/test_authority.py``'s).

Usage: ``python -m auv_lab.authority_check [--cases 500] [--seed 7] [--controller asmc]
[--model-memory-s S]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import sys
from pathlib import Path

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_lab.closed_loop import draw_variation, run_closed_loop, varied_case
from sitl.vehicle_config import load_vehicle

VEHICLE_FILE = Path(__file__).resolve().parents[1] / "config" / "vehicles" / "remus100.yaml"


def false_alarms(
    cases: int, seed: int = 7, cfg: ControlConfig | None = None, controller: str = "asmc"
) -> tuple[list[tuple[int, float, float]], int]:
    """``([(plant, speed m/s, time of lost s), ...], plants ever degraded)`` over ``cases``."""
    cfg = cfg or ControlConfig()
    vehicle = load_vehicle(VEHICLE_FILE)
    rng = random.Random(seed)
    alarms: list[tuple[int, float, float]] = []
    degraded = 0
    for i in range(cases):
        var = draw_variation(rng)
        plant, sc = varied_case(vehicle.plant, var)
        ctl = make_controller(cfg, controller)
        seen: dict[str, float] = {}

        def hook(t_s: float, c: object, seen: dict[str, float] = seen) -> None:
            health = c.authority.status().health  # type: ignore[attr-defined]
            seen.setdefault(health, t_s)

        run_closed_loop(ctl, plant, vehicle.sensors, sc, 100 + i, 20.0, hook)
        if "lost" in seen:
            alarms.append((i, var.speed_mps, seen["lost"]))
        degraded += "degraded" in seen
    return alarms, degraded


def main(argv: list[str] | None = None) -> int:
    """Print the false-alarm count over ``--cases`` healthy plants."""
    ap = argparse.ArgumentParser(prog="python -m auv_lab.authority_check", description=__doc__)
    ap.add_argument("--cases", type=int, default=500, help="healthy plants (default 500)")
    ap.add_argument("--seed", type=int, default=7, help="seed of the plant draw (default 7)")
    ap.add_argument(
        "--controller",
        choices=("asmc", "smc"),
        default="asmc",
        help="the sliding-mode law to fly (default asmc)",
    )
    ap.add_argument(
        "--model-memory-s",
        type=float,
        default=None,
        help="control.authority.model_memory_s for this run (default: the shipped value)",
    )
    args = ap.parse_args(argv)
    if args.cases < 1:
        ap.error(f"--cases must be at least 1, got {args.cases}")
    cfg = ControlConfig()
    if args.model_memory_s is not None:
        auth = dataclasses.replace(cfg.authority, model_memory_s=args.model_memory_s)
        cfg = dataclasses.replace(cfg, authority=auth)
    alarms, degraded = false_alarms(args.cases, args.seed, cfg, args.controller)
    share = 100.0 * len(alarms) / args.cases
    print(
        f"false lost alarms ({args.controller}): {len(alarms)}/{args.cases} ({share:.1f} %), "
        f"seed {args.seed}"
    )
    for i, speed, t_s in alarms:
        print(f"  plant {i}: {speed:.2f} m/s, lost at {t_s:.2f} s")
    print(f"plants ever degraded: {degraded}/{args.cases}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
