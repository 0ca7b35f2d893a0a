"""False ``lost`` alarms of the authority monitor over healthy plants of the Monte Carlo family.

Not a test (500 plants take a few minutes): it prints the count and each alarm (plant,
speed, time), for docs/authority.md. The plants are the test's draw
(``draw_variation`` from ``random.Random(seed)``: coefficients +-40 %, net buoyancy +-5 N,
speed 1-2 m/s) on the paper scenario, asmc (or ``--controller smc``) at 20 Hz, case ``i``
with noise seed ``100 + i`` (the first 100 are ``tests/control/test_authority.py``'s).

``--vehicle`` and ``--config`` fly another vehicle: its SITL file and the service config
whose ``control`` section (its nominal model) the law flies, e.g. the NPS AUV II
(``--vehicle config/vehicles/nps-auv2.yaml --config config/autopilot-nps-auv2.yaml``).

Usage: ``python -m auv_lab.authority_check [--cases 500] [--seed 7] [--controller asmc]
[--model-memory-s S] [--vehicle V.yaml --config C.yaml]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import sys
from pathlib import Path

from autopilot.config import load
from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_lab.closed_loop import draw_variation, run_closed_loop, varied_case
from sitl.vehicle_config import load_vehicle

VEHICLE_FILE = Path(__file__).resolve().parents[1] / "config" / "vehicles" / "remus100.yaml"


def false_alarms(
    cases: int,
    seed: int = 7,
    cfg: ControlConfig | None = None,
    controller: str = "asmc",
    vehicle_file: Path = VEHICLE_FILE,
) -> tuple[list[tuple[int, float, float, str]], int]:
    """``([(plant, speed m/s, time of lost s, reason), ...], plants ever degraded)``."""
    cfg = cfg or ControlConfig()
    vehicle = load_vehicle(vehicle_file)
    rng = random.Random(seed)
    alarms: list[tuple[int, float, float, str]] = []
    degraded = 0
    for i in range(cases):
        var = draw_variation(rng)
        plant, sc = varied_case(vehicle.plant, var)
        ctl = make_controller(cfg, controller)
        seen: dict[str, float] = {}
        why: list[str] = []

        def hook(
            t_s: float, c: object, seen: dict[str, float] = seen, why: list[str] = why
        ) -> None:
            st = c.authority.status()  # type: ignore[attr-defined]
            if st.health == "lost" and not why:
                why.append(st.reason)
            seen.setdefault(st.health, t_s)

        run_closed_loop(ctl, plant, vehicle.sensors, sc, 100 + i, 20.0, hook)
        if "lost" in seen:
            alarms.append((i, var.speed_mps, seen["lost"], why[0] if why else ""))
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
    ap.add_argument(
        "--vehicle",
        type=Path,
        default=VEHICLE_FILE,
        help="SITL vehicle file of the plants (default config/vehicles/remus100.yaml)",
    )
    ap.add_argument(
        "--config",
        type=Path,
        default=None,
        help="service config whose control section is flown (default: the declared one)",
    )
    args = ap.parse_args(argv)
    if args.cases < 1:
        ap.error(f"--cases must be at least 1, got {args.cases}")
    cfg = load(args.config).control if args.config is not None else ControlConfig()
    if args.model_memory_s is not None:
        auth = dataclasses.replace(cfg.authority, model_memory_s=args.model_memory_s)
        cfg = dataclasses.replace(cfg, authority=auth)
    alarms, degraded = false_alarms(args.cases, args.seed, cfg, args.controller, args.vehicle)
    share = 100.0 * len(alarms) / args.cases
    print(
        f"false lost alarms ({args.controller}): {len(alarms)}/{args.cases} ({share:.1f} %), "
        f"seed {args.seed}"
    )
    for i, speed, t_s, reason in alarms:
        print(f"  plant {i}: {speed:.2f} m/s, lost at {t_s:.2f} s: {reason}")
    print(f"plants ever degraded: {degraded}/{args.cases}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
