"""The authority monitor's say on the sliding-mode law's fin effectiveness ``B1``.

The :class:`~autopilot.control.authority.AuthorityMonitor` judges from the measured
response whether the stern plane acts as the model says (``ok``, ``degraded``, ``lost``).
This block is the controller's side of it: it feeds the monitor each tick's evidence
(:meth:`FinAuthority.observe`) and applies its verdict to the model the law flies:

* :meth:`FinAuthority.scaled` -- a law flying the nominal model plans with a confirmed
  weak fin (``B1`` times the monitor's ``law_scale`` while ``degraded``);
* :meth:`FinAuthority.floored` -- the adaptive law's ``|B1|`` floor while the fin is not
  known to be weak.

It holds no state of its own (the monitor's is reset with it); config: the
``AuthorityConfig`` section, the identifier's ``law_b_floor_fraction`` and the fin limit.
"""

from __future__ import annotations

from autopilot.control.authority import AuthorityConfig, AuthorityMonitor
from autopilot.control.identifier import RlsIdentifier
from autopilot.control.model import DiscreteModel
from autopilot.control.types import NAN


class FinAuthority:
    """The monitor's evidence and verdict for one controller (``adaptive``: asmc)."""

    def __init__(
        self,
        monitor: AuthorityMonitor,
        cfg: AuthorityConfig,
        b_floor_fraction: float,
        fin_limit_rad: float,
        adaptive: bool,
    ) -> None:
        self.monitor = monitor
        self.adaptive = adaptive
        self.reconfigure(cfg, b_floor_fraction, fin_limit_rad)

    def reconfigure(
        self, cfg: AuthorityConfig, b_floor_fraction: float, fin_limit_rad: float
    ) -> None:
        """New setting live (the monitor is reconfigured by its owner)."""
        self.cfg = cfg
        self.b_floor_fraction = b_floor_fraction
        self.fin_limit_rad = fin_limit_rad

    def observe(
        self,
        q: float,
        th: float,
        u_eff: float,
        model: DiscreteModel,
        nom: DiscreteModel,
        ident: RlsIdentifier | None,
        last_saturated: bool,
        last_s: float,
        dt_s: float,
    ) -> None:
        """Feed the authority monitor this tick's evidence.

        What it expects (:class:`~autopilot.control.authority.AuthoritySample`): the raw
        measured ``q, theta`` (not the observer's), ``u_eff`` the lagged mean fin the
        identifier regresses on, the row of the model the law uses this tick (identified,
        or nominal on a fallback), the nominal ``B1`` at the measured speed, the
        identifier's ``P_bb`` and ``p0`` (NaN without one), and the law's saturation and
        ``s`` from the previous tick (none after a safe tick), the nominal ``A12`` and the
        fin limit (the pitch the fin at its limit holds at this speed), and the nominal
        ``A11`` (with ``A12``: what a nominal fin at its stop would have moved by now).

        The identified fin effectiveness is the running identifier's ``B1`` (smc runs one
        as evidence only; asmc's is the law's own unless it fell back), so a weak fin is
        found whichever model the law flies; :meth:`scaled` applies the verdict.
        """
        if not self.cfg.enabled:
            return
        # the row the response test predicts with: the law's model for asmc, the
        # identifier's (evidence only) for smc, whose law flies the nominal one
        row = ident.p if ident is not None and not self.adaptive else model.row
        self.monitor.observe(
            q,
            th,
            u_eff,
            row[0],
            row[1],
            ident.p[2] if ident is not None else nom.b1,
            nom.b1,
            ident.cov[2][2] if ident is not None else NAN,
            ident.p0 if ident is not None else NAN,
            last_saturated,
            last_s,
            dt_s,
            nom.a12,
            self.fin_limit_rad,
            nom.a11,
        )

    def scaled(self, model: DiscreteModel, fallback: bool) -> DiscreteModel:
        """The law's model with a ``degraded`` fin's ``B1`` rescaled.

        A law flying the nominal model (smc; asmc on an identifier fallback) multiplies its
        ``B1`` by the monitor's ``law_scale`` while the monitor says ``degraded``: the
        equivalent control, the switching term and the governor's authority limits then
        plan with the weak fin. asmc's identified ``B1`` already is the weak fin's (the
        monitor's verdict is built from it), so it is not scaled again.
        """
        ac = self.cfg
        if (self.adaptive and not fallback) or not (ac.enabled and ac.rescale_law):
            return model
        st = self.monitor.status()
        if st.health != "degraded":
            return model
        return DiscreteModel(model.a11, model.a12, model.b1 * st.law_scale, model.dt_s)

    def floored(self, model: DiscreteModel, nom: DiscreteModel, fallback: bool) -> DiscreteModel:
        """The adaptive law's model with ``|B1|`` at least ``law_b_floor_fraction`` of nominal.

        The identified ``b`` is the effective one of a regression without the heave: on slow,
        heave-coupled plants the Munk moment answers a pitch change within a tick and the
        estimate reads the fin as a third of nominal (down to the identifier's own
        ``beta_min`` floor), so a law dividing by it has three times the gain the plant
        needs and limit-cycles fin stop to fin stop. A fin that weak is not believed
        without the authority monitor's evidence: while it says ``ok`` the law flies at
        least the floor; once it confirms a weak fin (``degraded``, or ``lost``) the estimate
        is flown as it is. Only the law's model: the identifier, its status and the
        authority monitor keep the estimate. A law flying the nominal model (smc, a
        fallback) is not touched.
        """
        frac = self.b_floor_fraction
        if not self.adaptive or fallback or frac <= 0.0 or abs(model.b1) >= frac * abs(nom.b1):
            return model
        if not self.monitor.ok:
            return model
        return DiscreteModel(model.a11, model.a12, frac * nom.b1, model.dt_s)
