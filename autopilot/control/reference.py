"""The reference stage: the governor's depth reference, limited by the model's fin authority.

The :class:`~autopilot.control.governor.ReferenceGovernor` shapes the reference
``r = (q_r, theta_r, z_r)`` toward the target; this stage gives it the limits of the model
the law flies this tick: the reference's pitch acceleration at most a share of the fin
authority ``|beta| * limit``, its pitch at most what that authority can hold against the
restoring moment (``hold_authority_fraction``), less the tracking margin.

Pure; config: the ``GovernorConfig`` section and the fin limit as a value. Its state is the
governor's (:meth:`ReferenceStage.reset`, the governor's own snapshot fields).
"""

from __future__ import annotations

import math

from autopilot.control.governor import (
    PITCH_ACCEL_FLOOR_RADPS2,
    GovernorConfig,
    Reference,
    ReferenceGovernor,
)
from autopilot.control.model import DiscreteModel
from autopilot.control.types import NAN


class ReferenceStage:
    """The governor of one controller with the model's authority limits."""

    def __init__(
        self, governor: ReferenceGovernor, cfg: GovernorConfig, fin_limit_rad: float
    ) -> None:
        self.governor = governor
        self.reconfigure(cfg, fin_limit_rad)

    def reconfigure(self, cfg: GovernorConfig, fin_limit_rad: float) -> None:
        """New limits live (the governor is reconfigured by its owner); the reference is kept."""
        self.cfg = cfg
        self.fin_limit_rad = fin_limit_rad
        # the pitch limit when it does not depend on the model (NaN when it does)
        self.fixed_pitch_limit_rad = NAN
        if cfg.hold_authority_fraction <= 0.0:
            self.fixed_pitch_limit_rad = self.pitch_limit(math.inf, math.inf)

    def reset(self) -> None:
        """Forget the reference (the next step starts it bumplessly from the state)."""
        self.governor.reset()

    @property
    def cruise_pitch_limit_rad(self) -> float:
        """The pitch the cruise runs at: the fixed limit, else ``theta_max``."""
        lim = self.fixed_pitch_limit_rad
        return lim if lim == lim else self.cfg.theta_max_rad

    def step(
        self,
        target_depth_m: float,
        x: tuple[float, float, float],
        model: DiscreteModel,
        u0: float,
        w_b: float,
    ) -> tuple[Reference, Reference, float, bool]:
        """``(r(k), r(k+1), pitch limit, started)`` from the governor.

        ``x = (q, theta, z)`` as the law sees them (seeds a bumpless start; ``started`` is
        True on the tick the reference started: the integral restarts with it).
        """
        gov = self.governor
        q, th, z = x
        started = False
        if not gov.started:
            gov.start(z, th, q)
            started = True
        gov.leash(z, target_depth_m)
        now = Reference(gov.q_radps, gov.theta_rad, gov.z_m)
        t = model.dt_s
        gc = self.cfg
        acc_lim = math.inf
        authority = abs(model.b1) / t * self.fin_limit_rad  # |beta|*limit, rad/s^2
        if gc.fin_authority_fraction > 0.0:
            # never below the follower's own floor: slower, it overshoots its command, and a
            # reference that cannot pitch out of its dive runs past the target
            acc_lim = max(PITCH_ACCEL_FLOOR_RADPS2, gc.fin_authority_fraction * authority)
        pitch_lim = self.fixed_pitch_limit_rad
        if pitch_lim != pitch_lim:  # NaN: the limit depends on the model (hold authority)
            pitch_lim = self.pitch_limit(authority, -model.a12 / t)
        nxt = gov.advance(target_depth_m, u0, t, w_b, acc_lim, pitch_lim, z - now.z_m)
        return now, nxt, pitch_lim, started

    def pitch_limit(self, authority: float, restoring: float) -> float:
        """The reference's pitch limit: ``theta_max``, capped where the model's fin
        (``authority`` = ``|beta|*limit``) cannot hold it against the restoring moment
        (``-alpha_th``, if ``hold_authority_fraction`` is on), less the tracking margin."""
        gc = self.cfg
        pitch_lim = gc.theta_max_rad
        if gc.hold_authority_fraction > 0.0:
            hold = gc.hold_authority_fraction * authority
            if restoring > hold:
                pitch_lim = min(pitch_lim, math.asin(hold / restoring))
        if gc.tracking_margin_rad > 0.0 and gc.sine_kinematics:  # theta_r within lim - margin
            pitch_lim = max(0.01, pitch_lim - gc.tracking_margin_rad)
        elif gc.tracking_margin_rad > 0.0:  # the reference stays inside sin(lim) - margin
            pitch_lim = math.asin(max(0.01, math.sin(pitch_lim) - gc.tracking_margin_rad))
        return pitch_lim
