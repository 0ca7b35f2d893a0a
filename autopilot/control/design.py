"""Gains from the vehicle's model: the sliding surface's speed follows its fin authority.

The declared sliding poles (``surface.sliding_poles_per_s``) were tuned on the REMUS 100
(:data:`REFERENCE_VEHICLE`) with a 20 deg stern plane. On another vehicle what sets how much
pitch acceleration a metre of depth error may ask for is its fin authority per inertia,
``|beta| = |M_uu_delta| u0^2 / (Iyy - M_qdot)``. With ``r = |beta(vehicle)| /
|beta(REMUS)|`` at the same speed the poles are the declared ones times ``min(1, r)^(1/4)``:
the rule the surface already applies to a lower fin limit
(:class:`~autopilot.control.surface.SurfaceStage`), extended to a weaker fin; a stronger fin
keeps the declared poles (faster poles only raise the fin's noise gain). The governor needs
no such rule (its pitch acceleration is already a share of the model's ``|beta| * limit``),
and scaling its other limits with ``r`` made weak-fin vehicles settle later. At REMUS's
model ``r = 1`` and the result is the declared configuration itself. Pure: (config) ->
config; the controllers apply it when ``gains`` is ``model`` (docs/control.md "Gains from
the model").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from autopilot.control.config import ControlConfig
from autopilot.control.model import VehicleNominal, nominal_params
from autopilot.control.surface import SurfaceConfig
from auv_common.settings import iter_params

#: The vehicle the declared defaults were tuned on (REMUS 100, design section 5).
REFERENCE_VEHICLE = VehicleNominal()

#: The speed (m/s) at which authorities are compared (the reference's nominal speed).
REFERENCE_SPEED_MPS = REFERENCE_VEHICLE.nominal_speed_mps

#: Exponent of the poles' scaling with the authority ratio (the fin-limit rule's).
POLE_EXPONENT = 0.25


def fin_authority_radps2(vehicle: VehicleNominal, speed_mps: float = REFERENCE_SPEED_MPS) -> float:
    """``|beta|`` (rad/s^2 per rad of fin) of the vehicle's nominal model at ``speed_mps``."""
    return abs(nominal_params(vehicle, speed_mps).beta)


def authority_ratio(vehicle: VehicleNominal) -> float:
    """``r``: the vehicle's fin authority over the reference vehicle's, at the same speed.

    ``|M_uu_delta| / (Iyy - M_qdot)`` over REMUS's: a property of the vehicle, not of its
    speed (the controllers already follow the measured speed: the surface is designed at
    ``u0``, the governor's acceleration share uses ``|beta(u0)|``).
    """
    return fin_authority_radps2(vehicle) / fin_authority_radps2(REFERENCE_VEHICLE)


@dataclass(frozen=True)
class DesignedGains:
    """What :func:`derive` gives (for the docs and the tests)."""

    authority_ratio: float  # r, uncapped
    pole_scale: float  # min(1, r)^(1/4)
    sliding_poles_per_s: tuple[float, ...]


def derive(cfg: ControlConfig) -> DesignedGains:
    """The sliding poles of ``cfg`` scaled to ``cfg.vehicle``'s fin authority."""
    r = authority_ratio(cfg.vehicle)
    scale = min(1.0, r) ** POLE_EXPONENT
    info = next(p for p in iter_params(SurfaceConfig) if p.key == "sliding_poles_per_s")
    lo = -math.inf if info.lo is None else info.lo
    hi = math.inf if info.hi is None else info.hi
    poles = tuple(min(max(p * scale, lo), hi) for p in cfg.surface.sliding_poles_per_s)
    return DesignedGains(authority_ratio=r, pole_scale=scale, sliding_poles_per_s=poles)


def design_gains(cfg: ControlConfig) -> ControlConfig:
    """``cfg`` with the derived gains when ``cfg.gains == "model"``, else ``cfg`` itself.

    At the reference authority or above, ``cfg`` itself (the same object).
    """
    if cfg.gains != "model":
        return cfg
    d = derive(cfg)
    if d.pole_scale == 1.0:
        return cfg
    surface = dataclasses.replace(cfg.surface, sliding_poles_per_s=d.sliding_poles_per_s)
    return dataclasses.replace(cfg, surface=surface)
