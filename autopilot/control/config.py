"""Typed, bounded configuration of the control core (the factory: :mod:`autopilot.control.factory`).

Each section is declared beside the block that reads it (``VehicleNominal`` in
:mod:`~autopilot.control.model`, ``IdentifierConfig`` in :mod:`~autopilot.control.identifier`,
``SurfaceConfig``, ``LawConfig``, ``GovernorConfig``, ``ObserverConfig``, ``PidConfig`` and
``AuthorityConfig`` in theirs); :class:`ControlConfig` nests them under the YAML keys and
MAVLink prefixes and checks what spans two sections. Every value is declared once with its
default, bounds, unit and doc (:func:`auv_common.settings.param`). The declared defaults ARE
the tuned ones: a service YAML nests this object under ``control:`` and only states what it
changes.
The tick period ``T`` is never configured here: controllers receive ``dt_s`` each
step and rebuild their discrete model from it (20 Hz default, 10-50 Hz supported).
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.control.authority import AuthorityConfig
from autopilot.control.governor import GovernorConfig
from autopilot.control.identifier import IdentifierConfig
from autopilot.control.law import LawConfig
from autopilot.control.model import VehicleNominal
from autopilot.control.observer import FixedModelObserverConfig, ObserverConfig
from autopilot.control.pid import PidConfig
from autopilot.control.surface import SurfaceConfig
from auv_common.settings import param, section

CONTROLLERS = ("asmc", "smc", "pid")


@dataclass(frozen=True)
class ControlConfig:
    """The whole control core: which controller, and every piece's parameters."""

    controller: str = param(
        "asmc",
        mavlink="AP_CONTROLLER",
        choices=CONTROLLERS,
        doc="asmc: adaptive SMC; smc: same law, fixed nominal model; pid: cascaded PID",
    )
    vehicle: VehicleNominal = section(
        VehicleNominal, doc="nominal model coefficients", mavlink="VEH"
    )
    identifier: IdentifierConfig = section(IdentifierConfig, doc="online identifier", mavlink="ID")
    surface: SurfaceConfig = section(SurfaceConfig, doc="sliding surface", mavlink="SURF")
    law: LawConfig = section(LawConfig, doc="sliding-mode law and output limits", mavlink="LAW")
    governor: GovernorConfig = section(GovernorConfig, doc="reference governor", mavlink="GOV")
    observer: ObserverConfig = section(
        ObserverConfig, doc="depth and pitch observer (asmc)", mavlink="OBSE"
    )
    smc_observer: FixedModelObserverConfig = section(
        FixedModelObserverConfig,
        doc="depth and pitch observer of the fixed-model SMC (smc)",
        mavlink="SMCO",
    )
    pid: PidConfig = section(PidConfig, doc="cascaded PID baseline", mavlink="PID")
    authority: AuthorityConfig = section(
        AuthorityConfig, doc="stern-plane authority monitor", mavlink="AUTH"
    )
    gains: str = param(
        "model",
        mavlink="AP_GAINS",
        choices=("model", "declared"),
        doc="model: the sliding poles are the declared ones (tuned on REMUS) times "
        "min(1, r)^(1/4), r the vehicle's fin authority |M_uu_delta|/(Iyy - M_qdot) over "
        "REMUS's (autopilot/control/design.py); declared: the declared poles as they are",
    )

    def __post_init__(self) -> None:
        if self.surface.design == "poles":
            n_need = 3 if self.surface.integral else 2
            if len(self.surface.sliding_poles_per_s) < n_need:
                raise ValueError(
                    f"surface.sliding_poles_per_s needs {n_need} poles "
                    f"(integral={self.surface.integral}), got "
                    f"{len(self.surface.sliding_poles_per_s)}"
                )
        if self.vehicle.min_speed_mps >= self.vehicle.max_speed_mps:
            raise ValueError("vehicle.min_speed_mps must be below vehicle.max_speed_mps")
