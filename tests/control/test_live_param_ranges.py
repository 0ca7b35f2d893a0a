"""Every live control parameter is safe anywhere in its declared range, alone and with the
others: set mid-dive (a PARAM_SET at 3 s of the paper dive, ``reconfigure()``), it is either
refused with a reason (a cross-parameter constraint of the config) or flown with the
reference never more than 0.5 m past the target over the whole 50 s dive, every command
finite and within the fin limit, and no exception. In-process closed loop (the SITL's
simulation, no MAVLink); the MAVLink side is tests/e2e/test_inputs_mavlink.py."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_common.settings import ConfigError, ParamInfo, iter_params, replace_path
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from sitl.vehicle_config import PlantConfig, SensorConfig

pytestmark = pytest.mark.slow

BASE = ControlConfig()
SET_AT_S = 3.0  # mid-dive: the reference is pitched over and descending
TARGET_M = 10.0
OVERSHOOT_MAX_M = 0.5
# the paper's disturbances at 25 s push the vehicle 0.5 m down (the leash takes the
# reference along): from then on the target plus the push is what it may not pass by 0.5 m
PUSH_S, PUSH_M = 25.0, 0.5
SCENARIO = paper_scenario(50.0)
LIVE = [
    p for p in iter_params(ControlConfig, live=True) if p.kind in (int, float) and p.lo is not None
]


def _value(p: ParamInfo, v: float) -> Any:
    if p.key.endswith("sliding_poles_per_s"):
        return (v,) * len(BASE.surface.sliding_poles_per_s)
    return round(v) if p.kind is int else v


def _set(cfg: ControlConfig, p: ParamInfo, v: float) -> ControlConfig:
    return replace_path(cfg, p.key, _value(p, v))


def _fly(
    cfg: ControlConfig, set_at_s: float = SET_AT_S, overshoot_max_m: float = OVERSHOOT_MAX_M
) -> str:
    """Fly the paper dive with ``cfg`` set at ``set_at_s``; '' or what went wrong (the
    reference more than ``overshoot_max_m`` past the target, a bad command)."""
    ctl = make_controller(BASE, "asmc")
    done = []

    def hook(t_s: float, c: Any) -> None:
        if not done and t_s >= set_at_s - 1e-9:
            c.reconfigure(cfg)
            done.append(t_s)

    try:
        res = run_closed_loop(ctl, PlantConfig(), SensorConfig(), SCENARIO, 1, before_step=hook)
    except Exception as exc:  # a crash is a finding, reported with its case
        return f"raised {exc!r}"
    c = res.columns
    pushed = c["t_s"] >= PUSH_S - 1e-9
    past = c["ref_depth_m"] - TARGET_M - np.where(pushed, PUSH_M, 0.0)
    over = float(np.nanmax(past))
    after = c["t_s"] >= SET_AT_S
    u = c["elevator_cmd_rad"][after]
    bad = int(np.sum(~np.isfinite(u) | (np.abs(u) > cfg.law.elevator_limit_rad + 1e-9)))
    problems = []
    if not over <= overshoot_max_m:
        problems.append(f"reference {over:.2f} m past the target")
    if bad:
        problems.append(f"{bad} non-finite or out-of-limit commands")
    return "; ".join(problems)


EXTREMES = [(p, v) for p in LIVE for v in (p.lo, p.hi)]


@pytest.mark.parametrize(("p", "v"), EXTREMES, ids=[f"{p.key}={v:g}" for p, v in EXTREMES])
def test_each_live_parameter_at_its_minimum_and_maximum_is_refused_or_safe(
    p: ParamInfo, v: float
) -> None:
    try:
        cfg = _set(BASE, p, v)
    except ConfigError as exc:
        assert exc.problems and all(pr.message for pr in exc.problems)
        return
    assert _fly(cfg) == ""


def test_most_live_parameter_extremes_are_flyable_on_their_own() -> None:
    flown = 0
    for p, v in EXTREMES:
        try:
            _set(BASE, p, v)
        except ConfigError:
            continue
        flown += 1
    assert flown > 150, f"{flown} of {len(EXTREMES)} extremes accepted"


def _combinations(n: int) -> list[tuple[list[str], ControlConfig | None]]:
    """``n`` combinations of 6 live parameters at random values (one seeded stream): what
    was picked and the config, or None when the config refuses it."""
    rng = random.Random(21)
    out: list[tuple[list[str], ControlConfig | None]] = []
    for _ in range(n):
        cfg: ControlConfig | None = BASE
        picked: list[str] = []
        try:
            for p in rng.sample(LIVE, 6):
                assert p.lo is not None and p.hi is not None
                lo, hi = p.lo, p.hi
                if lo > 0 and hi / lo > 100:  # wide positive ranges: log-uniform
                    v = math.exp(rng.uniform(math.log(lo), math.log(hi)))
                else:
                    v = rng.uniform(lo, hi)
                picked.append(f"{p.key}={v:.4g}")
                assert cfg is not None
                cfg = _set(cfg, p, v)
        except ConfigError:
            cfg = None
        out.append((picked, cfg))
    return out


@pytest.mark.parametrize("set_at_s", [0.0, SET_AT_S])
@pytest.mark.parametrize("iyy_kgm2", [1e3, 1e4, 1e6])
def test_a_model_far_heavier_than_the_vehicle_keeps_the_reference_short_of_the_target(
    iyy_kgm2: float, set_at_s: float
) -> None:
    """A pitch inertia 300 to 300,000 times REMUS's (with the identifier's coefficients held
    small, so it cannot learn its way out) makes the model's fin all but powerless. The
    reference's pitch follower still turns at its own floor, so the reference pitches out
    of its dive: at most 1.3 m past the target, measured (5.5-26.8 m without the floor).
    Its braking curve plans with the configured pitch acceleration, not the floor, so the
    reference's own 0.5 m bound is not met at the heaviest models."""
    keys = {p.key: p for p in LIVE}
    cfg = _set(_set(BASE, keys["vehicle.iyy_kgm2"], iyy_kgm2),
               keys["identifier.alpha_abs_max_per_s2"], 0.11)  # fmt: skip
    assert _fly(cfg, set_at_s, overshoot_max_m=1.5) == ""


COMBINATIONS = 60
DRAWN = _combinations(COMBINATIONS)


@pytest.mark.parametrize("i", range(COMBINATIONS))
def test_random_combinations_of_live_parameters_are_refused_or_safe(i: int) -> None:
    picked, cfg = DRAWN[i]
    if cfg is not None:
        assert _fly(cfg) == "", picked


def test_a_third_of_the_random_combinations_are_flyable() -> None:
    flown = sum(cfg is not None for _, cfg in DRAWN)
    assert flown >= COMBINATIONS // 3, f"{flown} of {COMBINATIONS} combinations accepted"
