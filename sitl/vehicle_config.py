"""Declared configuration of the simulated REMUS 100: plant coefficients and sensor models.

Every number the SITL physics uses lives here with its default, bounds, unit and
doc, and is overridden from ``config/vehicles/remus100.yaml`` (sections ``plant:``
and ``sensors:``). The defaults equal that file so a missing key never changes the
vehicle silently.

Coefficient names follow Prestero (2001) with the unit appended. Units "per rad"
are spelled ``per_radian`` on purpose: a key ending in ``_rad`` may be written
``_deg`` in YAML and is then multiplied by pi/180, which is the wrong direction
for a coefficient *per* radian.

Sign conventions (NED body frame): ``w`` heave (down positive), ``q`` pitch rate
and ``theta`` pitch (nose-up positive), ``z`` depth (down positive), ``delta``
stern plane (positive gives a nose-down moment, ``M_uu_delta < 0``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auv_common.settings import ConfigError, Problem, build, param, read_yaml, section
from auv_common.shipped import shipped

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class PlantConfig:
    """Rigid-body, hydrostatic and hydrodynamic constants of the vertical-plane plant."""

    # --- rigid body and hydrostatics (origin at the centre of buoyancy) ---
    mass_kg: float = param(30.48, lo=1.0, hi=1e5, unit="kg", doc="vehicle mass m")
    weight_n: float = param(299.0, lo=1.0, hi=1e7, unit="N", doc="weight W = m g")
    buoyancy_n: float = param(
        301.0,
        lo=1.0,
        hi=1e7,
        unit="N",
        doc="buoyancy B; B > W is net positive (rises). Prestero measured 306 N; "
        "301 N (+2 N net) is a trimmed vehicle",
    )
    zg_m: float = param(
        0.0196, lo=-1.0, hi=1.0, unit="m", doc="centre of gravity below the centre of buoyancy"
    )
    iyy_kg_m2: float = param(3.45, lo=0.01, hi=1e6, unit="kg m^2", doc="pitch inertia Iyy")
    # --- added mass ---
    z_wdot_kg: float = param(-35.5, lo=-1e6, hi=0.0, unit="kg", doc="heave added mass")
    z_qdot_kg_m_per_radian: float = param(
        -1.93, lo=-1e6, hi=1e6, unit="kg m/rad", doc="heave force from pitch accel."
    )
    m_wdot_kg_m: float = param(
        -1.93, lo=-1e6, hi=1e6, unit="kg m", doc="pitch moment from heave acceleration"
    )
    m_qdot_kg_m2_per_radian: float = param(
        -4.88, lo=-1e6, hi=0.0, unit="kg m^2/rad", doc="pitch added inertia"
    )
    # --- lift, body and fin terms (multiplied by u) ---
    z_uw_kg_per_m: float = param(
        -28.6, lo=-1e6, hi=1e6, unit="kg/m", doc="combined body/fin lift in heave (u w)"
    )
    z_uq_kg_per_radian: float = param(
        -5.22, lo=-1e6, hi=1e6, unit="kg/rad", doc="added-mass cross term + fin lift (u q)"
    )
    m_uw_kg: float = param(
        24.0, lo=-1e6, hi=1e6, unit="kg", doc="Munk moment + body/fin lift (u w)"
    )
    m_uq_kg_m_per_radian: float = param(
        -2.00, lo=-1e6, hi=1e6, unit="kg m/rad", doc="pitch damping (u q)"
    )
    z_uu_delta_kg_per_m_radian: float = param(
        -9.64, lo=-1e6, hi=1e6, unit="kg/(m rad)", doc="stern-plane heave force (u^2 delta)"
    )
    m_uu_delta_kg_per_radian: float = param(
        -6.15,
        lo=-1e6,
        hi=1e6,
        unit="kg/rad",
        doc="stern-plane pitch moment (u^2 delta); negative: +delta pitches nose down",
    )
    # --- quadratic cross-flow drag ---
    z_ww_kg_per_m: float = param(
        -131.0, lo=-1e7, hi=0.0, unit="kg/m", doc="heave cross-flow drag (w |w|)"
    )
    m_ww_kg: float = param(3.18, lo=-1e6, hi=1e6, unit="kg", doc="pitch moment (w |w|)")
    m_qq_kg_m2_per_radian2: float = param(
        -188.0, lo=-1e7, hi=0.0, unit="kg m^2/rad^2", doc="pitch drag (q |q|)"
    )
    # --- speed, stern plane, integration ---
    speed_mps: float = param(
        1.5, lo=0.0, hi=5.0, unit="m/s", doc="surge u0 held by the assumed speed loop"
    )
    speed_reference: str = param(
        "water",
        choices=("water", "ground"),
        doc="what the speed loop holds: 'water' (propeller RPM, u through water = u0) or "
        "'ground' (u through water = u0 - horizontal current)",
    )
    fin_tau_s: float = param(
        0.1, lo=0.0, hi=5.0, unit="s", doc="stern-plane first-order lag (0 = instantaneous)"
    )
    fin_limit_rad: float = param(
        20.0 * _DEG, lo=1.0 * _DEG, hi=45.0 * _DEG, unit="rad", doc="stern-plane limit (+-)"
    )
    physics_hz: float = param(
        200.0, lo=20.0, hi=10000.0, unit="Hz", doc="RK4 rate, independent of telemetry"
    )
    # --- initial state (a scenario's `initial:` overrides these) ---
    initial_depth_m: float = param(0.0, lo=-5.0, hi=6000.0, unit="m", doc="initial depth")
    initial_pitch_rad: float = param(
        0.0, lo=-80.0 * _DEG, hi=80.0 * _DEG, unit="rad", doc="initial pitch (nose-up +)"
    )
    initial_heave_mps: float = param(0.0, lo=-5.0, hi=5.0, unit="m/s", doc="initial heave w")
    initial_pitch_rate_radps: float = param(
        0.0, lo=-5.0, hi=5.0, unit="rad/s", doc="initial pitch rate q"
    )

    def __post_init__(self) -> None:
        det = (self.mass_kg - self.z_wdot_kg) * (self.iyy_kg_m2 - self.m_qdot_kg_m2_per_radian) - (
            self.z_qdot_kg_m_per_radian * self.m_wdot_kg_m
        )
        if det <= 0.0:
            raise ValueError("mass matrix with added mass is not positive definite")

    @property
    def net_buoyancy_n(self) -> float:
        """B - W: positive means the vehicle floats up when the stern plane is idle."""
        return self.buoyancy_n - self.weight_n


@dataclass(frozen=True)
class SensorConfig:
    """Noise, bias and conversion constants of the simulated depth and attitude sensors.

    Noise is Gaussian, drawn from a ``random.Random`` seeded by the simulation, so a
    run with the same seed is bit-for-bit the same. A scenario with ``noise: false``
    turns the random part off; biases stay.
    """

    depth_noise_m: float = param(
        0.02, lo=0.0, hi=10.0, unit="m", doc="depth noise std (ArduSub SITL: 2 cm)"
    )
    pitch_noise_rad: float = param(
        0.1 * _DEG, lo=0.0, hi=10.0 * _DEG, unit="rad", doc="pitch noise std (AHRS)"
    )
    pitch_rate_noise_radps: float = param(
        0.3 * _DEG, lo=0.0, hi=20.0 * _DEG, unit="rad/s", doc="pitch-rate noise std (gyro)"
    )
    depth_bias_m: float = param(0.0, lo=-100.0, hi=100.0, unit="m", doc="constant depth bias")
    pitch_bias_rad: float = param(
        0.0, lo=-10.0 * _DEG, hi=10.0 * _DEG, unit="rad", doc="constant pitch bias"
    )
    pitch_rate_bias_radps: float = param(
        0.0, lo=-10.0 * _DEG, hi=10.0 * _DEG, unit="rad/s", doc="constant gyro bias"
    )
    surface_pa: float = param(
        102000.0,
        lo=50000.0,
        hi=150000.0,
        unit="Pa",
        doc="absolute pressure at the surface (weather moves it by about 3 kPa); the simulated "
        "flight controller reports it as BARO1/BARO2_GND_PRESS, as ArduSub calibrates at boot. "
        "Not the standard 101325 Pa on purpose: a service that assumes it is 7 cm off",
    )
    spec_grav: float = param(
        1.0, lo=0.9, hi=1.1, unit="1", doc="water specific gravity (ArduSub BARO_SPEC_GRAV)"
    )


@dataclass(frozen=True)
class VehicleConfig:
    """The physics part of a SITL vehicle file: ``plant:`` and ``sensors:``."""

    plant: PlantConfig = section(PlantConfig, "vertical-plane plant")
    sensors: SensorConfig = section(SensorConfig, "sensor models")


# Top-level sections of a vehicle file that belong to other parts of the SITL.
OTHER_SECTIONS: tuple[str, ...] = ("mavlink",)


def vehicle_from_mapping(
    data: Mapping[str, Any] | None, source: str, other_sections: tuple[str, ...] = OTHER_SECTIONS
) -> VehicleConfig:
    """Build the physics config from a parsed vehicle file, skipping ``other_sections``."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError([Problem(source, "<top>", "expected a mapping")])
    mine = {k: v for k, v in data.items() if k not in other_sections}
    return build(VehicleConfig, mine, source)


def load_vehicle(
    path: str | Path, other_sections: tuple[str, ...] = OTHER_SECTIONS
) -> VehicleConfig:
    """Load ``plant:`` and ``sensors:`` of a vehicle YAML file (other known sections skipped)."""
    return vehicle_from_mapping(read_yaml(path), str(path), other_sections)


DEFAULT_VEHICLE_PATH = shipped("vehicles/remus100.yaml")
