"""The identifier's supervision block: lifecycle, health verdicts, reset and status."""

from __future__ import annotations

import math
import random

from autopilot.control.config import ControlConfig
from autopilot.control.model import DiscreteModel, nominal_params
from autopilot.control.supervision import IdentifierSupervisor

T = 0.05
CFG = ControlConfig()
NOM = DiscreteModel.from_continuous(nominal_params(CFG.vehicle, 1.5), T)


def fly(sup: IdentifierSupervisor, seconds: float, nom: DiscreteModel = NOM, seed: int = 4):
    """The nominal model's own pitch motion under a varying fin, through ``sup``."""
    rng = random.Random(seed)
    q = th = 0.0
    out = []
    for k in range(round(seconds / nom.dt_s)):
        u = 0.15 * math.sin(0.7 * k * nom.dt_s) + 0.1 * math.sin(2.3 * k * nom.dt_s)
        out.append(sup.identify(nom, 1.5, q + rng.gauss(0.0, 0.01), th, u))
        q, th = nom.a11 * q + nom.a12 * th + nom.b1 * u, th + nom.dt_s * q
    return out


def test_supervision_reset_forgets_the_identifier_and_its_verdicts() -> None:
    sup = IdentifierSupervisor(CFG.identifier, adaptive=True)
    fresh = sup.status()
    assert not fresh.running and math.isnan(fresh.j_id)
    fly(sup, 5.0)
    st = sup.status()
    assert st.running and math.isfinite(st.j_id) and sup.identifier.updates > 0
    sup.reset()
    assert sup.status() == fresh and sup.identifier is None


def test_a_diverged_identifier_falls_back_to_the_nominal_model_and_restarts() -> None:
    sup = IdentifierSupervisor(CFG.identifier, adaptive=True)
    fly(sup, 1.0)
    wrong = NOM.row[0] - 0.1, NOM.row[1] * 10.0, NOM.row[2] * 0.2
    sup.identifier.set_estimate(wrong)
    sup.identifier.restart_covariance(1e-9)  # it cannot re-learn: it stays wrong
    steps = fly(sup, CFG.identifier.fallback_after_s + 2.0)
    st = sup.status()
    assert st.fallbacks == 1 and st.fallback  # judged diverged once; the law flies nominal
    model, _d, _e, _updated, fallback = steps[-1]
    assert fallback and model == NOM
    assert sup.identifier is not None and sup.identifier.p[1] != wrong[1]  # restarted


def test_smc_supervision_runs_the_identifier_as_evidence_only() -> None:
    sup = IdentifierSupervisor(CFG.identifier, adaptive=False)
    steps = fly(sup, 5.0)
    assert all(model == NOM and not fb for model, _d, _e, _u, fb in steps)
    assert sup.status().running and sup.identifier.updates > 0


def test_a_new_tick_period_carries_the_estimate_over_through_the_continuous_model() -> None:
    sup = IdentifierSupervisor(CFG.identifier, adaptive=True)
    fly(sup, 5.0)
    before = DiscreteModel(*sup.identifier.p[:3], T).continuous()
    slow = DiscreteModel.from_continuous(nominal_params(CFG.vehicle, 1.5), 2 * T)
    sup.identify(slow, 1.5, 0.0, 0.0, 0.0)  # rescaled, no regression across the change
    after = DiscreteModel(*sup.identifier.p[:3], 2 * T).continuous()
    assert math.isclose(after.alpha_q, before.alpha_q, rel_tol=1e-9)
    assert math.isclose(after.beta, before.beta, rel_tol=1e-9)
