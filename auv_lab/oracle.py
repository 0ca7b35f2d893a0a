"""An oracle controller: what a controller that knows the plant can do at all.

The other side of the fair spec's check of which plants cannot settle in time
(:func:`auv_lab.spec.pitch_limited_settling_s`): a model-predictive controller that reads
the simulation's *true* state and model each tick and plans the fin over the next
``blocks x block_s`` seconds, by a cross-entropy search over piecewise-constant fin
sequences rolled out on the true nonlinear 4-state model (heave, Munk moment, restoring
moment, fin lag). It meets the scenario's events as they come. The cost is the depth
error, a steep penalty on pitch beyond ``theta_max`` (so the limit holds within about a
degree), and the depth error and rate at the end of the horizon.

A lab tool only: it needs the truth (the ``observe`` hook of
:func:`auv_lab.closed_loop.run_closed_loop`) and about 30 s of CPU per campaign case.
``python -m auv_lab.oracle config/campaigns/monte-carlo.yaml 55 68`` flies the named
cases of a campaign and prints each one's verdict under the fair spec.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.control.config import ControlConfig
from autopilot.control.types import ControlStatus, Measurement
from auv_lab.campaign.case import draw, fly_inprocess, setup
from auv_lab.campaign.config import load_campaign
from auv_lab.metrics import Metrics
from sitl.plant import derivatives
from sitl.simulation import Simulation
from sitl.vehicle_config import PlantConfig


@dataclass(frozen=True)
class OracleConfig:
    """The oracle's planning: horizon, search effort and cost weights."""

    blocks: int = 12  # fin blocks in the horizon
    block_s: float = 0.5  # seconds per block (horizon 6 s)
    samples: int = 256  # fin sequences per search round
    rounds: int = 6  # cross-entropy rounds per tick
    elite_fraction: float = 0.1  # the best share of the samples the next round draws around
    sigma0_rad: float = 0.15  # initial spread of the fin draws
    sigma_min_rad: float = 0.01
    pitch_penalty: float = 30000.0  # per (rad beyond theta_max)^2 per second
    seed: int = 0


class OracleMpc:
    """The oracle as a :class:`~autopilot.control.types.Controller` (bound to a simulation)."""

    name = "oracle"

    def __init__(
        self, plant: PlantConfig, theta_max_rad: float, cfg: OracleConfig = OracleConfig()
    ) -> None:
        self.plant = plant
        self.theta_max_rad = theta_max_rad
        self.cfg = cfg
        self._sim: Simulation | None = None
        self.reset()

    def bind(self, sim: Simulation) -> None:
        """Read the truth of ``sim`` from now on (the ``observe`` hook of the loop)."""
        self._sim = sim

    def reset(self) -> None:
        self._mean = np.zeros(self.cfg.blocks)
        self._ticks = 0
        self._rng = np.random.default_rng(self.cfg.seed)
        self._status = ControlStatus(controller=self.name, elevator_cmd_rad=0.0)

    def reconfigure(self, cfg: ControlConfig) -> None:
        """Nothing to reconfigure: the oracle flies the true model."""

    def status(self) -> ControlStatus:
        return self._status

    def _cost(self, fins: np.ndarray, target_m: float, dt_s: float) -> np.ndarray:
        """Roll each fin sequence (rows) out on the true model; its cost."""
        sim = self._sim
        assert sim is not None
        k = sim.coefficients
        t = sim.truth()
        n = fins.shape[0]
        w = np.full(n, t["heave_mps"])
        q = np.full(n, t["pitch_rate_radps"])
        z = np.full(n, t["depth_m"])
        th = np.full(n, t["pitch_rad"])
        fin = np.full(n, t["fin_rad"])
        tau = self.plant.fin_tau_s
        lag = 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0
        steps = max(1, round(self.cfg.block_s / dt_s))
        cost = np.zeros(n)
        zdot = np.zeros(n)
        for b in range(self.cfg.blocks):
            cmd = fins[:, b]
            for _ in range(steps):
                fin = fin + lag * (cmd - fin)
                w_dot, q_dot, zdot, _, _ = derivatives(k, w, q, z, th, fin)
                w, q = w + dt_s * w_dot, q + dt_s * q_dot
                z = z + dt_s * zdot
                th = th + dt_s * q
                e = z - target_m
                beyond = np.maximum(0.0, np.abs(th) - self.theta_max_rad)
                cost += dt_s * (
                    np.minimum(e * e, 4.0 * np.abs(e)) + self.cfg.pitch_penalty * beyond**2
                )
        return cost + 2.0 * (z - target_m) ** 2 + 2.0 * zdot**2

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        """Plan the fin for the horizon and apply its first block (rad, within the limit)."""
        cfg = self.cfg
        lim = self.plant.fin_limit_rad
        if not math.isfinite(target_depth_m) or self._sim is None:
            return 0.0
        if self._ticks and self._ticks % max(1, round(cfg.block_s / dt_s)) == 0:
            self._mean = np.concatenate([self._mean[1:], self._mean[-1:]])  # a block passed
        mean = self._mean
        sigma = np.full(cfg.blocks, cfg.sigma0_rad)
        keep = max(4, int(cfg.samples * cfg.elite_fraction))
        for _ in range(cfg.rounds):
            fins = np.clip(
                mean + sigma * self._rng.standard_normal((cfg.samples, cfg.blocks)), -lim, lim
            )
            fins[0] = mean
            best = fins[np.argsort(self._cost(fins, target_depth_m, dt_s))[:keep]]
            mean = best.mean(axis=0)
            sigma = np.maximum(best.std(axis=0), cfg.sigma_min_rad)
        self._mean = mean
        self._ticks += 1
        u = float(np.clip(mean[0], -lim, lim))
        self._status = ControlStatus(controller=self.name, elevator_cmd_rad=u)
        return u


def fly_case(
    campaign_path: Path, index: int, cfg: OracleConfig = OracleConfig()
) -> tuple[Metrics, dict[str, bool], float]:
    """The oracle on case ``index`` of a campaign: its metrics, the fair spec's verdict per
    criterion, and the plant's settling limit (s)."""
    campaign = load_campaign(campaign_path)
    case = setup(campaign, index, draw(campaign, index))
    oracle = OracleMpc(case.plant, case.control.governor.theta_max_rad, cfg)
    metrics = fly_inprocess(campaign, case, oracle, observe=oracle.bind)
    return metrics, case.plant_spec.judge(metrics), case.plant_spec.settling_limit_s


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m auv_lab.oracle CAMPAIGN CASE...``: the oracle's verdict per case."""
    ap = argparse.ArgumentParser(prog="python -m auv_lab.oracle", description=__doc__)
    ap.add_argument("campaign", type=Path, help="campaign file (config/campaigns/*.yaml)")
    ap.add_argument("cases", type=int, nargs="+", help="case indices to fly")
    args = ap.parse_args(argv)
    for index in args.cases:
        m, verdict, limit = fly_case(args.campaign, index)
        failed = [name for name, ok in verdict.items() if not ok]
        print(
            f"case {index}: {'meets the spec' if not failed else 'fails ' + ', '.join(failed)}; "
            f"settling {m.settling_time_s:.2f} s (limit {limit:.2f}), overshoot "
            f"{m.overshoot_m:.3f} m, recovery {m.recovery_time_s:.2f} s, peak pitch "
            f"{math.degrees(m.peak_pitch_rad):.1f} deg"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
