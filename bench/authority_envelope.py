"""The stern-plane authority verdict over the whole envelope, in-process (no MAVLink):
how long after each fault ``lost`` comes, and whether a healthy flight ever raises it.

    python bench/authority_envelope.py [--seeds N] [--plants N]

Cases (the closed loop of auv_lab.closed_loop: the bundled plant, asmc at 20 Hz):
- a fin jammed where it stands during a hold at 5 m, 0.3 s after the vehicle is nudged
  0.5 m down or up (so it stands nose-up or nose-down), at 1.0 / 1.25 / 1.5 / 2.0 m/s;
- a fin jammed where it stands 2, 5 and 8 s into the paper dive (0 -> 10 m, 1.5 m/s);
- a fin disconnected from the start while holding 2 m;
- the vehicle at 0 m/s holding 5 m (the fin has no authority: how long until it says so);
- no fault: paper, hold, speed change, and ``--plants`` varied plants (false ``lost``).
Prints one line per case: detection time after the fault (s) per noise seed.
"""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autopilot.control.config import ControlConfig  # noqa: E402
from autopilot.control.factory import make_controller  # noqa: E402
from auv_lab.closed_loop import (  # noqa: E402
    draw_variation,
    paper_scenario,
    run_closed_loop,
    varied_case,
)
from sitl.scenario import scenario_from_mapping  # noqa: E402
from sitl.vehicle_config import load_vehicle  # noqa: E402

VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")


def scenario(duration_s: float, depth_m: float, speed: float, events: list[dict[str, Any]]) -> Any:
    data = {
        "duration_s": duration_s,
        "initial": {"depth_m": depth_m, "speed_mps": speed},
        "events": [{"time_s": 0.0, "kind": "depth_target", "depth_m": depth_m}, *events],
    }
    return scenario_from_mapping(data, "bench")


def fly(sc: Any, seed: int, plant: Any = None, cfg: ControlConfig | None = None) -> list:
    """(t, status, fin command) before every tick."""
    ctl = make_controller(cfg or ControlConfig(), "asmc")
    out: list = []
    res = run_closed_loop(
        ctl, plant or VEHICLE.plant, VEHICLE.sensors, sc, seed, 20.0,
        lambda t, c: out.append((t, c.authority.status())),
    )  # fmt: skip
    cols = res.columns
    return [(t, st, u, th) for (t, st), u, th in
            zip(out, cols["elevator_cmd_rad"], cols["true_pitch_rad"], strict=True)]  # fmt: skip


def first_lost(trace: list, after_s: float = 0.0) -> tuple[float | None, str]:
    for t, st, _, _ in trace:
        if st.health == "lost":
            return round(t - after_s, 2), st.reason
    return None, ""


JAM_S = 14.3  # the hold jam: 0.3 s after the nudge, while the fin corrects it


def hold_jam(speed: float, nudge_m: float) -> Any:
    return scenario(30.0, 5.0, speed, [
        {"time_s": 14.0, "kind": "displace_depth", "delta_m": nudge_m},
        {"time_s": JAM_S, "kind": "fin_stuck"},
    ])  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--plants", type=int, default=0)
    ap.add_argument("--only", default="", help="comma list: hold,dive,shallow,zero,nominal,plants")
    args = ap.parse_args()
    only = set(args.only.split(",")) if args.only else None
    seeds = range(1, args.seeds + 1)

    def want(name: str) -> bool:
        return only is None or name in only

    if want("hold"):
        for speed in (1.0, 1.25, 1.5, 2.0):
            for nudge in (0.5, -0.5):
                got = []
                for seed in seeds:
                    tr = fly(hold_jam(speed, nudge), seed)
                    jam_u = next(u for t, _, u, _ in tr if t >= JAM_S - 0.05)
                    t, why = first_lost(tr, JAM_S)
                    peak = max(abs(th) for tt, _, _, th in tr if tt >= JAM_S)
                    got.append(f"{t} (fin {jam_u:+.3f}, peak pitch {peak:.2f})")
                print(f"hold jam {speed} m/s nudge {nudge:+}: {'; '.join(got)}  {why[:60]}")
    if want("dive"):
        for at in (2.0, 5.0, 8.0):
            got = []
            for seed in seeds:
                sc = scenario(30.0, 0.0, 1.5, [
                    {"time_s": 0.0, "kind": "depth_target", "depth_m": 10.0},
                    {"time_s": at, "kind": "fin_stuck"},
                ])  # fmt: skip
                tr = fly(sc, seed)
                t, why = first_lost(tr, at)
                peak = max(abs(th) for tt, _, _, th in tr if tt >= at)
                got.append(f"{t} (peak pitch {peak:.2f})")
            print(f"dive jam at {at} s: {'; '.join(got)}  {why[:60]}")
    if want("shallow"):
        got = []
        for seed in seeds:
            tr = fly(scenario(40.0, 2.0, 1.5, [{"time_s": 0.0, "kind": "fin_disconnected"}]), seed)
            got.append(str(first_lost(tr)[0]))
        print(f"disconnected from the start at 2 m: {'; '.join(got)}")
    if want("zero"):
        got = []
        for seed in seeds:
            tr = fly(scenario(60.0, 5.0, 0.0, []), seed)
            t, why = first_lost(tr)
            got.append(f"{t} {tr[-1][1].health}")
        print(f"0 m/s: {'; '.join(got)}  {why[:70]}")
    if want("nominal"):
        speed_change = scenario(60.0, 5.0, 1.5, [
            {"time_s": 0.0, "kind": "depth_target", "depth_m": 8.0},
            {"time_s": 15.0, "kind": "set_speed", "speed_mps": 1.0},
            {"time_s": 25.0, "kind": "depth_target", "depth_m": 4.0},
            {"time_s": 40.0, "kind": "set_speed", "speed_mps": 2.0},
            {"time_s": 45.0, "kind": "depth_target", "depth_m": 9.0},
        ])  # fmt: skip
        for name, sc in (("paper", paper_scenario()), ("hold", scenario(30.0, 5.0, 1.5, [])),
                         ("speed-change", speed_change)):  # fmt: skip
            lost = [first_lost(fly(sc, seed)) for seed in seeds]
            print(f"{name}: false lost {sum(t is not None for t, _ in lost)}/{len(lost)} {lost}")
    if want("plants") and args.plants:
        rng = random.Random(7)
        alarms = []
        for i in range(args.plants):
            var = draw_variation(rng)
            plant, sc = varied_case(VEHICLE.plant, var)
            t, why = first_lost(fly(sc, 100 + i, plant=plant))
            if t is not None:
                alarms.append((i, round(var.speed_mps, 2), t, why[:50]))
        print(f"{args.plants} varied plants: false lost {len(alarms)} {alarms}")


if __name__ == "__main__":
    main()
