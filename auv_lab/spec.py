"""The fair per-plant spec: one definition of what "meets the spec" means for a depth step.

Every quantity is stated for *that* plant, so a slow plant is not failed for physics no
controller can beat (docs/campaigns.md, "The fair per-plant spec", gives the reasoning):

* **settling bound** ``T = dz / (u sin(theta_max) + w_c)`` at the plant's own surge speed
  and the vertical current along the step; settling must take at most
  ``settle_factor x T``;
* **events shifted** to ``t_step + settle_factor x T + settled_window_s`` (their spacing
  kept), the run ending ``tail_s`` after the first;
* **windows relative to the event** ``t_e``: overshoot before it, the steady RMS just
  before it, recovery within ``recovery_max_s`` after it, the final steady RMS at the end.

Each criterion is a separate pass/fail (:data:`CRITERIA`). The metrics themselves are
:func:`auv_lab.metrics.compute_metrics`, called with this spec's windows (:meth:`Spec.metrics`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auv_common.settings import param
from auv_lab.metrics import Metrics, compute_metrics
from sitl.plant import derivatives, make_coefficients
from sitl.scenario import Scenario, disturbance_times_s
from sitl.simulation import Simulation
from sitl.vehicle_config import PlantConfig, SensorConfig

#: Criterion name -> (metric it reads, the Spec field holding its limit).
CRITERIA: dict[str, tuple[str, str]] = {
    "settling": ("settling_time_s", "settling_limit_s"),
    "overshoot": ("overshoot_m", "overshoot_max_m"),
    "steady_before": ("steady_rms_before_m", "steady_rms_max_m"),
    "steady_final": ("steady_rms_final_m", "steady_rms_max_m"),
    "recovery": ("recovery_time_s", "recovery_max_s"),
}


@dataclass(frozen=True)
class Spec:
    """The spec's constants (declared once; a campaign file's ``spec:`` section overrides)."""

    settle_factor: float = param(1.35, lo=1.0, hi=10.0, unit="1", doc="settling limit / bound T")
    settle_fraction: float = param(
        0.05, lo=0.001, hi=0.5, unit="1", doc="settled: within this share of |dz| of the target"
    )
    settled_window_s: float = param(
        9.0,
        lo=0.0,
        hi=600.0,
        unit="s",
        doc="from the settling limit to the first event (9 s: the nominal paper plant keeps "
        "its events at 25 s)",
    )
    overshoot_max_m: float = param(0.2, lo=0.0, hi=100.0, unit="m", doc="overshoot limit")
    steady_window_s: float = param(3.0, lo=0.1, hi=600.0, unit="s", doc="steady RMS window")
    steady_rms_max_m: float = param(0.05, lo=0.0, hi=100.0, unit="m", doc="steady RMS limit")
    recovery_band_m: float = param(
        0.1, lo=0.001, hi=100.0, unit="m", doc="recovered: back within this band for good"
    )
    recovery_max_s: float = param(
        8.0, lo=0.0, hi=600.0, unit="s", doc="recovery limit after the first event"
    )
    tail_s: float = param(25.0, lo=1.0, hi=3600.0, unit="s", doc="run length after the event")

    def __post_init__(self) -> None:
        if self.settled_window_s < self.steady_window_s:
            raise ValueError("settled_window_s must be at least steady_window_s")
        if self.tail_s < self.recovery_max_s + self.steady_window_s:
            raise ValueError("tail_s must be at least recovery_max_s + steady_window_s")

    def metrics(
        self, columns: Mapping[str, np.ndarray], event_times_s: tuple[float, ...]
    ) -> Metrics:
        """design §7 metrics of a run, with this spec's bands and windows."""
        return compute_metrics(
            columns,
            event_times_s,
            settle_fraction=self.settle_fraction,
            steady_window_s=self.steady_window_s,
            recovery_band_m=self.recovery_band_m,
        )


@dataclass(frozen=True)
class PlantSpec:
    """The spec instantiated for one plant: its bound, its limits and its event time."""

    step_time_s: float
    step_size_m: float
    speed_mps: float
    current_along_step_mps: float
    theta_max_rad: float
    settling_bound_s: float  # T = dz / (u sin(theta_max) + w_c)
    settling_limit_s: float  # settle_factor x T
    event_time_s: float  # first disturbance event (shifted)
    end_time_s: float
    overshoot_max_m: float
    steady_rms_max_m: float
    recovery_max_s: float

    def judge(self, m: Metrics) -> dict[str, bool]:
        """Each criterion of :data:`CRITERIA` pass (True) / fail; NaN (never settled) fails."""
        out = {}
        for name, (metric, limit) in CRITERIA.items():
            value = getattr(m, metric)
            out[name] = bool(math.isfinite(value) and value <= getattr(self, limit))
        return out

    def passed(self, m: Metrics) -> bool:
        """All criteria pass."""
        return all(self.judge(m).values())


def settling_bound_s(
    step_m: float, speed_mps: float, theta_max_rad: float, current_along_step_mps: float
) -> float:
    """``|dz| / (u sin(theta_max) + w_c)``: the pitch-limited dive time (inf if it cannot dive)."""
    rate = speed_mps * math.sin(theta_max_rad) + current_along_step_mps
    return abs(step_m) / rate if rate > 0.0 else math.inf


def _step(scenario: Scenario, plant: PlantConfig) -> tuple[float, float]:
    """(time, size) of the scenario's first depth target, from its initial depth."""
    z0 = scenario.initial.depth_m
    z0 = plant.initial_depth_m if z0 is None else z0
    t_s, z_target = _first_target(scenario)
    return t_s, z_target - z0


def _first_target(scenario: Scenario) -> tuple[float, float]:
    """(time, depth) of the scenario's first depth target; ValueError if it has none."""
    targets = [e for e in scenario.events if e.kind == "depth_target"]
    if not targets:
        raise ValueError(f"scenario {scenario.name!r} has no depth_target event: nothing to judge")
    return targets[0].time_s, float(targets[0].params["depth_m"])


def _current_at(scenario: Scenario, t_s: float) -> float:
    """Vertical current (down +) in force at ``t_s`` (the last current event at or before)."""
    w = 0.0
    for e in scenario.events:
        if e.kind == "current" and e.time_s <= t_s + 1e-9:
            w = float(e.params["vertical_mps"])
    return w


def plant_spec(
    scenario: Scenario, plant: PlantConfig, theta_max_rad: float, spec: Spec = Spec()
) -> PlantSpec:
    """The spec of this plant on ``scenario`` as it is (events where the scenario has them).

    :func:`fair_case` calls it on the shifted scenario; ``auv-experiment`` on the
    scenario file the user gave. The plant's speed is the scenario's initial speed (or
    the plant's ``speed_mps``). Raises ValueError if the scenario has no step; the bound
    is infinite when the plant cannot dive against the current.
    """
    t_step, dz = _step(scenario, plant)
    speed = scenario.initial.speed_mps
    speed = plant.speed_mps if speed is None else speed
    w_along = _current_at(scenario, t_step) * (1.0 if dz >= 0.0 else -1.0)
    bound = settling_bound_s(dz, speed, theta_max_rad, w_along)
    later = [t for t in disturbance_times_s(scenario) if t > t_step + 1e-9]
    return PlantSpec(
        step_time_s=t_step,
        step_size_m=dz,
        speed_mps=speed,
        current_along_step_mps=w_along,
        theta_max_rad=theta_max_rad,
        settling_bound_s=bound,
        settling_limit_s=spec.settle_factor * bound,
        event_time_s=later[0] if later else math.inf,
        end_time_s=scenario.duration_s,
        overshoot_max_m=spec.overshoot_max_m,
        steady_rms_max_m=spec.steady_rms_max_m,
        recovery_max_s=spec.recovery_max_s,
    )


def fair_case(
    scenario: Scenario, plant: PlantConfig, theta_max_rad: float, spec: Spec = Spec()
) -> tuple[Scenario, PlantSpec]:
    """The scenario with its events shifted for this plant, and the plant's spec.

    The plant's speed is the scenario's initial speed (or the plant's ``speed_mps``).
    Events at or before the step (initial buoyancy, current) stay; later ones move
    together so the first fires at ``t_step + settle_factor x T + settled_window_s``;
    the scenario then lasts ``tail_s`` more. Raises ValueError if the scenario has no
    step or the plant cannot dive against the current (the bound is infinite).
    """
    first = plant_spec(scenario, plant, theta_max_rad, spec)
    if not math.isfinite(first.settling_bound_s):
        rate = first.speed_mps * math.sin(theta_max_rad) + first.current_along_step_mps
        raise ValueError(
            f"u sin(theta_max) + w_c = {rate:.3f} m/s "
            "<= 0: the plant cannot reach the target against the current"
        )
    t_step = first.step_time_s
    t_event = t_step + first.settling_limit_s + spec.settled_window_s
    later = [t for t in disturbance_times_s(scenario) if t > t_step + 1e-9]
    shift = t_event - later[0] if later else 0.0
    events = tuple(
        dataclasses.replace(e, time_s=e.time_s + shift)
        if e.kind != "depth_target" and e.time_s > t_step + 1e-9
        else e
        for e in scenario.events
    )
    shifted = dataclasses.replace(
        scenario,
        events=tuple(sorted(events, key=lambda e: e.time_s)),
        duration_s=t_event + spec.tail_s,
    )
    return shifted, plant_spec(shifted, plant, theta_max_rad, spec)


#: Natural frequency (rad/s) of the pitch-over of :func:`pitch_limited_settling_s`'s way in.
WAY_IN_BANDWIDTH_RADPS = 1.0
# its tracking gains on the pitch-rate and pitch errors (1/s, 1/s^2)
_WAY_IN_GAIN_PER_S = 4.0
_WAY_IN_GAIN_PER_S2 = 4.0


def pitch_limited_settling_s(
    scenario: Scenario,
    plant: PlantConfig,
    theta_max_rad: float,
    spec: Spec = Spec(),
    dt_s: float = 0.02,
) -> float:
    """How soon this plant can reach its settling band within the pitch limit (s).

    The bound ``T`` leaves net buoyancy out, so on some slow, heavy plants no controller that
    keeps the pitch within ``theta_max`` can settle by ``settle_factor x T``. To tell them
    apart the plant is flown (noise-free, the scenario's events) with a pitch reference that
    turns smoothly (:data:`WAY_IN_BANDWIDTH_RADPS`) to ``-/+theta_max`` toward the target and
    stays there, with no pull-out, until the depth is within ``settle_fraction`` of the step;
    the fin follows it by inverting the *true* 4-state model
    (:attr:`sitl.simulation.Simulation.coefficients`), so the pitch is held at the limit
    wherever the stern plane can hold it. Not a proof: it is checked against the oracle MPC
    (docs/campaigns.md), and a PD on the pitch would not do (it loses the pitch on heavy slow
    plants). Returns ``inf`` if the band is not reached within three times the limit.
    """
    ps = plant_spec(scenario, plant, theta_max_rad, spec)
    quiet = dataclasses.replace(scenario, noise=False)
    sim = Simulation(plant, SensorConfig(), quiet, 0)
    toward = 1.0 if ps.step_size_m >= 0.0 else -1.0  # down +: a dive pitches nose-down
    theta_goal = -toward * theta_max_rad
    _, z_target = _first_target(scenario)
    band = spec.settle_fraction * abs(ps.step_size_m)
    t_end = ps.step_time_s + 3.0 * (
        ps.settling_limit_s if math.isfinite(ps.settling_limit_s) else 60.0
    )
    wn = WAY_IN_BANDWIDTH_RADPS
    th_r = q_r = math.nan
    while sim.time_s < t_end:
        truth = sim.truth()
        u = 0.0
        if sim.time_s >= ps.step_time_s:
            if abs(truth["depth_m"] - z_target) <= band:
                return sim.time_s - ps.step_time_s
            w, q, th = truth["heave_mps"], truth["pitch_rate_radps"], truth["pitch_rad"]
            if not math.isfinite(th_r):  # the reference starts where the vehicle is
                th_r, q_r = th, q
            qdot_r = wn * wn * (theta_goal - th_r) - 2.0 * wn * q_r
            k = sim.coefficients
            free = derivatives(k, w, q, truth["depth_m"], th, 0.0)[1]  # q_dot, fin at 0
            per_rad = derivatives(k, w, q, truth["depth_m"], th, 1.0)[1] - free  # linear in fin
            want = qdot_r + _WAY_IN_GAIN_PER_S * (q_r - q) + _WAY_IN_GAIN_PER_S2 * (th_r - th)
            u = (want - free) / per_rad if per_rad != 0.0 else 0.0
            th_r += dt_s * q_r
            q_r += dt_s * qdot_r
        sim.command_fin(max(-plant.fin_limit_rad, min(plant.fin_limit_rad, u)))
        sim.advance(dt_s)
    return math.inf


#: Heave (m/s) at which :func:`heave_coupling_ratio` weighs the Munk moment against the fin:
#: about the peak heave of a dive's pull-out and of the recovery from the 0.5 m displacement
#: (0.08-0.17 m/s on the slow plants of the shipped campaign).
COUPLING_HEAVE_MPS = 0.1

#: A plant at or above this heave coupling ratio counts as heave-coupled in a campaign.
COUPLED_RATIO = 1.0


def heave_coupling_ratio(
    plant: PlantConfig, speed_mps: float, heave_mps: float = COUPLING_HEAVE_MPS
) -> float:
    """The pitch moment a heave of ``heave_mps`` makes, over the whole stern plane's moment.

    ``|M_uw u w| / (|M_uu_delta| u^2 delta_max) = |M_uw| w / (|M_uu_delta| u delta_max)``.
    The Munk moment ``M_uw u w`` turns a pitching vehicle further (a nose-up pitch rate
    makes the vehicle sink relative to the water, ``w > 0``, and that pitches it further
    up), and the controller's model has no heave state: at a ratio of 1 or more a pull-out
    or a recovery that builds 0.1 m/s of heave leaves the fin, at its limit, unable to stop
    the pitch until the heave decays. A property of the plant alone (slow plants and a weak
    fin raise it), so a campaign can say which of its plants are hard for that reason.
    """
    k = make_coefficients(plant, speed_mps)
    fin = abs(k.m_fin) * plant.fin_limit_rad
    return abs(k.m_w) * heave_mps / fin if fin > 0.0 else math.inf


def describe(spec: Spec, plant: PlantSpec | None = None) -> str:
    """The spec in words (for reports), with one plant's figures when given."""
    text = (
        f"Settle within {spec.settle_fraction:.0%} of the step by {spec.settle_factor:g} x T, "
        "T = dz / (u sin(theta_max) + w_c) (the pitch-limited dive at the plant's own speed, "
        "with the vertical current along the step)"
    )
    if plant is not None:
        text += (
            f": here T = {abs(plant.step_size_m):.3g} m / ({plant.speed_mps:.3g} m/s x "
            f"sin {math.degrees(plant.theta_max_rad):.3g} deg + "
            f"{plant.current_along_step_mps:.3g} m/s) = {plant.settling_bound_s:.3g} s, limit "
            f"{plant.settling_limit_s:.3g} s, first event at {plant.event_time_s:.3g} s"
        )
    return text + (
        f". Overshoot <= {spec.overshoot_max_m:g} m before the event; steady RMS <= "
        f"{spec.steady_rms_max_m:g} m over the {spec.steady_window_s:g} s before the event and "
        f"the last {spec.steady_window_s:g} s of the run; back within "
        f"{spec.recovery_band_m:g} m for good within {spec.recovery_max_s:g} s of the event."
    )
