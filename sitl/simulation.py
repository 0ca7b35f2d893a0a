"""The SITL simulation facade (docs/contracts.md section 2): plant + fin + sensors + scenario.

Pure: no I/O, no clock. The MAVLink endpoint and in-process closed loops drive it::

    sim = Simulation(plant_cfg, sensor_cfg, scenario, seed=1)
    while not sim.done:
        meas = sim.sense()
        sim.command_fin(controller(meas))
        sim.advance(0.05)

Physics runs with fixed RK4 steps of ``1/plant.physics_hz`` on a grid anchored at
t = 0, whatever the ``advance`` durations are. A scenario event whose time falls
strictly inside a step splits that step there, so every event acts exactly at its
time; events at t = 0 fire in ``__init__``. The truth fields are documented in
docs/sitl-model.md (and :data:`TRUTH_FIELDS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl.plant import Coefficients, Plant
from sitl.scenario import ENDPOINT_KINDS, Event, Scenario
from sitl.sensors import Sensed, Sensors
from sitl.vehicle_config import PlantConfig, SensorConfig

__all__ = ["TRUTH_FIELDS", "Event", "Sensed", "Simulation"]

# Times closer than this (s) are the same instant (float grid arithmetic).
_TIME_EPS_S = 1e-9

TRUTH_FIELDS: dict[str, str] = {
    "t_s": "simulated time since start (s)",
    "depth_m": "depth z of the origin (centre of buoyancy), down + (m)",
    "pitch_rad": "pitch theta, nose-up + (rad)",
    "pitch_rate_radps": "pitch rate q, nose-up + (rad/s)",
    "heave_mps": "heave w relative to the water, body frame, down + (m/s)",
    "depth_rate_mps": "z_dot over ground, including vertical current (m/s)",
    "x_m": "along-track position over ground (m)",
    "surge_mps": "surge speed u through the water (m/s)",
    "fin_rad": "stern-plane angle after the lag (rad)",
    "fin_cmd_rad": "stern-plane command after clamping: what the servo echoes (rad)",
    "fin_fault": "0 linkage healthy, 1 fin_stuck, 2 fin_disconnected",
    "fin_gain": "fin effectiveness factor of a fin_gain event (1)",
    "current_vertical_mps": "vertical current, earth frame, down + (m/s)",
    "current_horizontal_mps": "horizontal current, along track (m/s)",
    "coef_scale": "factor applied to the hydrodynamic coefficients (1)",
    "net_buoyancy_n": "B - W, + rises (N)",
    "target_depth_m": "last depth_target of the scenario, NaN before the first (m)",
    "link_up": "1 while the MAVLink link is up, 0 during link_loss",
    "alpha_q": "M_q/(Iy - M_qdot), M_q = M_uq u (1/s)",
    "alpha_th": "-W zG/(Iy - M_qdot) (1/s^2)",
    "beta": "M_uu_delta u^2/(Iy - M_qdot) (1/s^2 per rad)",
}


def _end_s(ev: Event) -> float:
    """When a fault event's window closes (inf: it lasts to the end of the run)."""
    d = ev.params.get("duration_s")
    return math.inf if d is None else ev.time_s + d


class Simulation:
    """A REMUS 100 in a scenario: integrate, inject events, sense, report the truth."""

    def __init__(
        self, plant: PlantConfig, sensors: SensorConfig, scenario: Scenario, seed: int
    ) -> None:
        self.plant_cfg = plant
        self.sensor_cfg = sensors
        self.scenario = scenario
        self.seed = seed
        self._plant = Plant(plant)
        self._sensors = Sensors(sensors, seed, noise=scenario.noise)
        self._dt_s = 1.0 / plant.physics_hz
        self._decay = self._plant.fin_decay(self._dt_s)
        self._steps = 0  # whole physics steps since start (the grid)
        self._t_s = 0.0
        self._events = list(scenario.events)
        self._next_event = 0
        self._fired: list[Event] = []
        self._link_down_until_s = -1.0
        self._target_depth_m = math.nan
        # Fin faults: the servo takes (and echoes) every command; a jammed or broken
        # linkage keeps the physical plane at _linkage_rad until _linkage_end_s.
        self._servo_cmd_rad = 0.0
        self._linkage = 0  # 0 healthy, 1 stuck, 2 disconnected (truth "fin_fault")
        self._linkage_rad = 0.0
        self._linkage_end_s = math.inf
        self._fin_gain_end_s = math.inf
        self._before_surface: tuple[float, float] | None = None  # (buoyancy, speed)
        self._stats: dict[str, int] = {
            "physics_steps": 0,
            "events_fired": 0,
            "fin_nonfinite_ignored": 0,
            "fin_clamped": 0,
        }
        ic = scenario.initial
        p = self._plant
        if ic.depth_m is not None:
            p.z_m = ic.depth_m
        if ic.pitch_rad is not None:
            p.theta_rad = ic.pitch_rad
        if ic.heave_mps is not None:
            p.w_mps = ic.heave_mps
        if ic.pitch_rate_radps is not None:
            p.q_radps = ic.pitch_rate_radps
        if ic.fin_rad is not None:
            self._servo_cmd_rad = p.command_fin(ic.fin_rad)
            p.fin_rad = p.fin_cmd_rad
        if ic.speed_mps is not None:
            p.set_operating_point(speed_mps=ic.speed_mps)
        self._fire_due(0.0)

    # -- contract ------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated seconds since start."""
        return self._t_s

    @property
    def link_up(self) -> bool:
        """False during a link_loss event."""
        return self._t_s >= self._link_down_until_s - _TIME_EPS_S

    @property
    def done(self) -> bool:
        """True once the scenario's duration is reached."""
        return self._t_s >= self.scenario.duration_s - _TIME_EPS_S

    @property
    def coefficients(self) -> Coefficients:
        """The plant's model constants at its current operating point (read-only: an
        offline check that inverts the true model, such as the fair spec's pitch-limited
        way in, reads them; the controllers never do)."""
        return self._plant.k

    @property
    def stats(self) -> dict[str, int]:
        """Counters: physics steps, events fired, fin commands ignored/clamped, sensor faults."""
        out = dict(self._stats)
        for name, count in self._sensors.counts.items():
            out[f"samples_{name}"] = count
        return out

    def command_fin(self, fin_rad: float) -> None:
        """Set the stern-plane setpoint, clamped to +-limit; non-finite values are ignored.

        During a ``fin_stuck`` / ``fin_disconnected`` fault the servo still takes (and
        :meth:`sense` still echoes) the command, but the plane does not follow it.
        """
        try:
            value = float(fin_rad)
        except (TypeError, ValueError):
            value = math.nan
        if not math.isfinite(value):
            self._stats["fin_nonfinite_ignored"] += 1
            return
        self._servo_cmd_rad = self._plant.command_fin(value)
        if self._servo_cmd_rad != value:
            self._stats["fin_clamped"] += 1
        if self._linkage:
            self._plant.command_fin(self._linkage_rad)

    def surface(self, ascent: tuple[float, float] | None) -> None:
        """The flight controller's SURFACE mode: ``(net_buoyancy_n, speed_mps)`` from now on
        (buoyancy up, propeller stopped: the surge is an operating point here, so it changes
        at once, no coast-down); None restores the buoyancy and speed held before."""
        p = self._plant
        if ascent is not None:
            if self._before_surface is None:
                self._before_surface = (p.net_buoyancy_n, p.speed_mps)
            p.set_operating_point(net_buoyancy_n=ascent[0], speed_mps=ascent[1])
        elif self._before_surface is not None:
            buoyancy, speed = self._before_surface
            self._before_surface = None
            p.set_operating_point(net_buoyancy_n=buoyancy, speed_mps=speed)

    def advance(self, duration_s: float, record: Callable[[dict], None] | None = None) -> None:
        """Integrate ``duration_s`` seconds; events due in the interval act at their time.

        A non-positive or non-finite duration does nothing.

        ``record(truth)`` is called after every physics step (and after a split
        step's first part, at the event time, before the event is applied).
        """
        if not math.isfinite(duration_s) or duration_s <= 0.0:
            return
        t_end = self._t_s + duration_s
        dt = self._dt_s
        plant = self._plant
        while self._t_s < t_end - _TIME_EPS_S:
            next_grid = (self._steps + 1) * dt
            if next_grid < self._t_s + _TIME_EPS_S:  # float noise left us on the grid point
                self._steps += 1
                continue
            seg_end = min(next_grid, t_end)
            t_ev = self._next_event_time()
            if t_ev < seg_end - _TIME_EPS_S:
                seg_end = t_ev
            on_grid = abs(seg_end - next_grid) <= _TIME_EPS_S
            h = seg_end - self._t_s
            full = on_grid and abs(h - dt) <= _TIME_EPS_S
            if full and record is None:
                # Run as many whole steps as possible in one call (the fast path).
                n_free = int((min(t_end, t_ev) - self._t_s + _TIME_EPS_S) / dt)
                n = max(1, n_free)
                plant.step(dt, n, self._decay)
                self._steps += n
                self._stats["physics_steps"] += n
                self._t_s = self._steps * dt
            else:
                plant.step(h, 1, self._decay if full else None)
                self._stats["physics_steps"] += 1
                if on_grid:
                    self._steps += 1
                    self._t_s = self._steps * dt
                else:
                    self._t_s = seg_end
            if record is not None:
                record(self.truth())
            self._fire_due(self._t_s)
        if abs(self._t_s - t_end) <= _TIME_EPS_S:
            self._t_s = t_end if abs(t_end - self._steps * dt) > _TIME_EPS_S else self._steps * dt

    def take_events(self) -> list[Event]:
        """Events fired since the last call (those at t = 0 fired in ``__init__``)."""
        out, self._fired = self._fired, []
        return out

    def sense(self) -> Sensed:
        """Seeded noisy sensor readings now; ``None`` where a sensor is dropped out."""
        p = self._plant
        depth, pitch, rate = self._sensors.sample(self._t_s, p.z_m, p.theta_rad, p.q_radps)
        return Sensed(
            time_s=self._t_s,
            depth_m=depth,
            pitch_rad=pitch,
            pitch_rate_radps=rate,
            fin_cmd_rad=self._servo_cmd_rad,
            fin_rad=p.fin_rad,
            speed_mps=p.k.u_mps,
        )

    def truth(self) -> dict[str, float]:
        """Ground truth now; every field is listed in :data:`TRUTH_FIELDS`."""
        p = self._plant
        k = p.k
        return {
            "t_s": self._t_s,
            "depth_m": p.z_m,
            "pitch_rad": p.theta_rad,
            "pitch_rate_radps": p.q_radps,
            "heave_mps": p.w_mps,
            "depth_rate_mps": p.depth_rate_mps(),
            "x_m": p.x_m,
            "surge_mps": k.u_mps,
            "fin_rad": p.fin_rad,
            "fin_cmd_rad": self._servo_cmd_rad,
            "fin_fault": float(self._linkage),
            "fin_gain": p.fin_gain,
            "current_vertical_mps": k.cz_mps,
            "current_horizontal_mps": k.cx_mps,
            "coef_scale": k.scale,
            "net_buoyancy_n": p.net_buoyancy_n,
            "target_depth_m": self._target_depth_m,
            "link_up": 1.0 if self.link_up else 0.0,
            "alpha_q": k.alpha_q,
            "alpha_th": k.alpha_th,
            "beta": k.beta,
        }

    # -- events --------------------------------------------------------------------------------
    def _next_event_time(self) -> float:
        t = min(self._linkage_end_s, self._fin_gain_end_s)
        if self._next_event < len(self._events):
            return min(t, self._events[self._next_event].time_s)
        return t

    def _fire_due(self, t_s: float) -> None:
        # faults end before events at the same instant act (a new fault may start then)
        if self._linkage_end_s <= t_s + _TIME_EPS_S:
            self._linkage, self._linkage_end_s = 0, math.inf
            self._plant.command_fin(self._servo_cmd_rad)  # follows the servo again, lagged
        if self._fin_gain_end_s <= t_s + _TIME_EPS_S:
            self._fin_gain_end_s = math.inf
            self._plant.set_operating_point(fin_gain=1.0)
        while (
            self._next_event < len(self._events)
            and self._events[self._next_event].time_s <= t_s + _TIME_EPS_S
        ):
            ev = self._events[self._next_event]
            self._next_event += 1
            self._apply(ev)
            self._fired.append(ev)
            self._stats["events_fired"] += 1

    def _apply(self, ev: Event) -> None:
        """Act on one event inside the simulation (depth targets are for the endpoint)."""
        p = self._plant
        a = ev.params
        kind = ev.kind
        if kind == "depth_target":
            self._target_depth_m = a["depth_m"]
        elif kind in ENDPOINT_KINDS:
            pass  # the flight controller's side: sitl.endpoint acts on it
        elif kind == "scale_coefficients":
            p.set_operating_point(scale=a["factor"], scale_added_mass=a.get("added_mass", True))
        elif kind == "displace_depth":
            p.z_m += a["delta_m"]
        elif kind == "set_speed":
            p.set_operating_point(speed_mps=a["speed_mps"])
        elif kind == "current":
            p.set_operating_point(
                current_vertical_mps=a["vertical_mps"], current_horizontal_mps=a["horizontal_mps"]
            )
        elif kind == "buoyancy":
            p.set_operating_point(net_buoyancy_n=a["net_buoyancy_n"])
        elif kind == "sensor_dropout":
            self._sensors.dropout(a["sensor"], ev.time_s, a["duration_s"])
        elif kind == "sensor_freeze":
            self._sensors.freeze(a["sensor"], ev.time_s, a["duration_s"])
        elif kind == "sensor_glitch":
            self._sensors.glitch(a["sensor"], a["magnitude"])
        elif kind == "link_loss":
            self._link_down_until_s = max(self._link_down_until_s, ev.time_s + a["duration_s"])
        elif kind in ("fin_stuck", "fin_disconnected"):
            angle = a.get("angle_rad") if kind == "fin_stuck" else 0.0
            # the plane stays where it jams (or streamlines at trim at once when loose)
            p.fin_rad = p.command_fin(p.fin_rad if angle is None else angle)
            self._linkage = 1 if kind == "fin_stuck" else 2
            self._linkage_rad = p.fin_rad
            self._linkage_end_s = _end_s(ev)
        elif kind == "fin_gain":
            p.set_operating_point(fin_gain=a["factor"])
            self._fin_gain_end_s = _end_s(ev)
        elif kind in ("fc_param", "speed_reading"):
            pass  # what the flight controller reports: the endpoint acts on it
        else:  # the loader only admits declared kinds
            raise ValueError(f"unknown event kind {kind!r}")
