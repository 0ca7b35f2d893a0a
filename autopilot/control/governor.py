"""Reference governor: a smooth, pitch-limited reference ``r = [q_r, theta_r, z_r]``.

A 10 m step fed raw to the sliding law would saturate it for seconds. The governor turns
the target depth into a trajectory of the model's own kinematics (forward Euler, as the
discrete model), so ``Delta r(k+1)`` in eq. (18) is exactly what the model can follow: an
outer loop limits the depth rate to ``u0 sin(theta_max)`` plus the drift ``w_b`` (the
observer's, :mod:`autopilot.control.observer`) and asks for the pitch that flies it; an
inner one follows that pitch as a critically damped second-order system with bounded
``q_r`` and ``qdot_r`` (the controller tightens ``qdot_max`` to a share of the model's fin
authority), so the feed-forward never asks for more fin than the vehicle has; while the
vehicle lags the reference the depth-rate command is cut in proportion to the lag. It
never reads the clock: :meth:`ReferenceGovernor.advance` is given ``u0`` and ``T``. The
equations, the braking curve and the leash: docs/control.md section 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auv_common.settings import param

# The least pitch acceleration the reference's pitch follower may be limited to: below it,
# it overshoots its command and rings (0.02 rad/s^2: the reference 5.4 m past the target).
# The model's fin authority tightens the limit no further.
PITCH_ACCEL_FLOOR_RADPS2 = 0.05


@dataclass(frozen=True)
class GovernorConfig:
    """Reference governor: a smooth [q_r, theta_r, z_r] consistent with the model kinematics.

    Depth rate is limited to ``u0*sin(theta_max)``; ``theta_r = -z_r_dot/u0``;
    ``q_r = theta_r_dot`` with its own rate and acceleration limits, so a 10 m step
    asks for neither more pitch nor more fin than the vehicle has.
    """

    theta_max_rad: float = param(
        math.radians(30.0),
        mavlink="THETA_MAX",
        lo=math.radians(1.0),
        hi=math.radians(60.0),
        unit="rad",
        doc="pitch limit of the reference (sets the pitch-limited settling bound)",
    )
    pitch_rate_max_radps: float = param(
        0.3, mavlink="PIT_RATE_MAX", lo=0.01, hi=2.0, unit="rad/s", doc="limit on q_r"
    )
    pitch_accel_max_radps2: float = param(
        0.35,
        mavlink="PIT_ACC_MAX",
        lo=PITCH_ACCEL_FLOOR_RADPS2,
        hi=10.0,
        unit="rad/s^2",
        doc="limit on q_r_dot (fin authority); at least 0.05: below it the pitch follower "
        "overshoots its command and rings (0.02: the reference 5.4 m past the target)",
    )
    pitch_bandwidth_radps: float = param(
        2.0,
        mavlink="PIT_BW",
        lo=0.1,
        hi=20.0,
        unit="rad/s",
        doc="natural frequency of the theta_r follower",
    )
    fin_authority_fraction: float = param(
        0.7,
        mavlink="FIN_AUT_FRAC",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="share of the model's fin authority |beta|*limit the reference may use for pitch "
        "acceleration (0 = off)",
    )
    hold_authority_fraction: float = param(
        0.0,
        mavlink="HOL_AUT_FRAC",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="share of the fin authority that may hold pitch against the model's restoring "
        "moment: caps theta_r where |alpha_th|*sin(theta) exceeds it (0 = off)",
    )
    tracking_feedback_per_s: float = param(
        0.3,
        mavlink="TRACK_FEEDBA",
        lo=0.0,
        hi=10.0,
        unit="1/s",
        doc="closed-loop reference model: depth-rate command gains k*(z - z_r), pulling the "
        "reference back toward a vehicle that lags it (0 = open-loop reference)",
    )
    tracking_margin_rad: float = param(
        0.0,
        mavlink="TRACK_MARGIN",
        lo=0.0,
        hi=math.radians(20.0),
        unit="rad",
        doc="the controller keeps the reference pitch and the surface's pitch demand this far "
        "inside sin(theta_max): room for the vehicle's own overshoot of the reference pitch",
    )
    depth_time_constant_s: float = param(
        1.5,
        mavlink="DEP_T_C",
        lo=0.1,
        hi=100.0,
        unit="s",
        doc="z_r approach time constant near the target",
    )
    sine_kinematics: bool = param(
        True,
        mavlink="SINE_KINEMAT",
        doc="depth kinematics z_dot = -u0 sin(theta) + w_b in the reference, the depth observer "
        "and the law's depth row, and the pitch limit bounds theta itself (false: the "
        "small-angle -u0 theta, with theta bounded by sin(theta_max))",
    )
    braking_pitch_rate_radps: float = param(
        0.1,
        mavlink="BRA_PIT_RATE",
        lo=0.01,
        hi=2.0,
        unit="rad/s",
        doc="braking curve: the depth-rate command is also bounded by sqrt(2 u0 q_b |z_t - z_r|), "
        "the rate a pitch-out at q_b can stop within the remaining distance; at most "
        "pitch_rate_max_radps and half pitch_bandwidth_radps (without it the reference "
        "overshoots the target)",
    )
    drift_in_rate_limit: bool = param(
        True,
        mavlink="DR_IN_RA_LIM",
        doc="the depth-rate limit is w_b +- u0 sin(theta_max) (the estimated drift adds to what "
        "the pitch gives) instead of +- u0 sin(theta_max)",
    )
    braking_speed_exponent: float = param(
        0.5,
        mavlink="BRA_SPE_EXPO",
        lo=0.0,
        hi=3.0,
        unit="1",
        doc="the braking pitch rate scales with (u0/braking_reference_speed_mps)^n: a slow "
        "vehicle (less fin authority, more heave lag) starts its pitch-out earlier (0 = off)",
    )
    braking_reference_speed_mps: float = param(
        1.5,
        mavlink="BRA_REF_SPEE",
        lo=0.1,
        hi=10.0,
        unit="m/s",
        doc="speed at which braking_pitch_rate_radps holds",
    )
    braking_heave_m_per_radian: float = param(
        0.55,
        mavlink="BRAKIN_HEAVE",
        lo=0.0,
        hi=5.0,
        unit="m/rad",
        doc="the braking distance is shortened by this times the pitch the pull-out still has "
        "to take out (|theta_hold - theta_r|, while theta_r points toward the target): the "
        "depth the pull-out's heave adds, which the model's kinematics leave out (0 = off; "
        "the REMUS quasi-steady heave per radian, (m + Z_uq)/(-Z_uw), is 0.88)",
    )
    leash_m: float = param(
        0.12,
        mavlink="LEASH",
        lo=0.0,
        hi=100.0,
        unit="m",
        doc="the reference depth is kept within this distance of the vehicle's: a vehicle "
        "pushed further away (a displacement, a disturbance) pulls z_r along, and the "
        "governor plans the way back (0 = off)",
    )

    def __post_init__(self) -> None:
        # The braking curve plans a pitch-out at braking_pitch_rate_radps: a reference that
        # cannot turn that fast, or follows its pitch command slower than that, overshoots
        # the target by metres when the limit is lowered mid-dive.
        q_b = self.braking_pitch_rate_radps
        if q_b > self.pitch_rate_max_radps:
            raise ValueError(
                f"governor.pitch_rate_max_radps {self.pitch_rate_max_radps:g} is below the "
                f"braking pitch rate {q_b:g} (governor.braking_pitch_rate_radps): the "
                "reference could not pitch out as its braking curve plans"
            )
        if q_b > 0.5 * self.pitch_bandwidth_radps:
            raise ValueError(
                f"governor.pitch_bandwidth_radps {self.pitch_bandwidth_radps:g} is below the "
                f"minimum {2.0 * q_b:g} (twice governor.braking_pitch_rate_radps): the pitch "
                "follower would be slower than the braking pitch-out"
            )


@dataclass(frozen=True)
class Reference:
    """One reference sample (``q_r`` rad/s, ``theta_r`` rad, ``z_r`` m)."""

    q_radps: float
    theta_rad: float
    z_m: float


def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


class ReferenceGovernor:
    """Stateful reference generator: :meth:`current` is ``r(k)``, :meth:`advance` ``r(k+1)``."""

    def __init__(self, cfg: GovernorConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget the reference; the next :meth:`start` (or step) re-seeds it."""
        self.started = False
        self.cruising = False  # the last advance() ran at the pitch-limited rate
        self.z_m = 0.0
        self.theta_rad = 0.0
        self.q_radps = 0.0

    def reconfigure(self, cfg: GovernorConfig) -> None:
        """New limits live; the reference state is kept."""
        self.cfg = cfg

    def start(self, depth_m: float, pitch_rad: float, pitch_rate_radps: float = 0.0) -> None:
        """Seed the reference at the vehicle's state (bumpless start).

        ``r = [q, theta, z]`` of the vehicle as it is, so that ``e = x - r`` is zero and
        nothing steps: a pitch beyond the limit is not clamped (:meth:`advance` brings it
        back inside, never further out), and the pitch rate only to ``pitch_rate_max``.
        """
        self.z_m = depth_m
        self.theta_rad = pitch_rad
        self.q_radps = _clamp(pitch_rate_radps, self.cfg.pitch_rate_max_radps)
        self.started = True
        self.cruising = False

    def leash(self, depth_m: float, target_depth_m: float) -> None:
        """Keep ``z_r`` within ``leash_m`` of the vehicle's depth (``leash_m`` 0: off).

        A vehicle pushed away from its reference (a displacement, a strong disturbance)
        pulls ``z_r`` along to ``leash_m`` from it, and :meth:`advance` then plans the
        way back as it plans any depth change: pitch-limited, braking to the target. The
        law then never sees more than ``leash_m`` of depth error, so the fin does not
        saturate for seconds and the integral is not wound up by the displacement. Never
        pulled past the target: a vehicle that overshoots on its way in leaves the
        reference at the target (the law brings it back).
        """
        leash = self.cfg.leash_m
        if leash <= 0.0 or abs(depth_m - self.z_m) <= leash:
            return
        pulled = depth_m - math.copysign(leash, depth_m - self.z_m)
        if (pulled - target_depth_m) * (self.z_m - target_depth_m) < 0.0:
            pulled = target_depth_m
        self.z_m = pulled

    def pull_ahead(self, depth_m: float, target_depth_m: float) -> float:
        """In the cruise, move ``z_r`` to a vehicle that runs ahead of it; return the lead (m).

        The cruise is where the reference dives or climbs at its pitch-limited rate, short
        of its braking curve (:attr:`cruising`, set by the last :meth:`advance`). A vehicle
        ahead of ``z_r`` there (between it and the target) is faster than the model's
        kinematics say: a drift (current, buoyancy) the drift estimate has not caught yet.
        Held back to ``z_r``, it would pitch below the limit and lose that help; moved
        along, its pitch stays at the limit, and the lead it had is the measure of the
        missed drift the caller can learn from (0 when nothing was moved). Never past the
        target, never outside the cruise: braking and the hold keep the reference as planned.
        """
        if not self.cruising:
            return 0.0
        lead = depth_m - self.z_m
        err = target_depth_m - self.z_m
        if lead * err <= 0.0 or abs(lead) >= abs(err):
            return 0.0
        self.z_m = depth_m
        return lead

    def _heave_lead(self, err: float, speed_mps: float, depth_bias_mps: float, sine: bool) -> float:
        """The depth (m) the pull-out's heave still adds on the way to the target.

        Pitching back from ``theta_r`` to the hold pitch (the one that cancels the drift,
        ``w_b/u0``) turns the vehicle, and a turning vehicle slips sideways to its axis: a
        nose-up pitch rate builds heave ``w > 0`` (down) through ``(m + Z_uq) u q``, a
        nose-down one ``w < 0``. In a dive's or a climb's pull-out that heave carries the
        vehicle further toward the target, about ``K_h`` per radian of pitch taken out
        (quasi-steady, ``w = K_h q`` with ``K_h = (m + Z_uq)/(-Z_uw)``), projected on the
        vertical by ``cos(theta_r)``. The kinematics ``z_dot = w_b - u0 sin(theta)`` of the
        reference leave it out, so without it a slow, heave-coupled vehicle overshoots the
        braking curve. Counted only while the reference points toward the target.
        """
        hold = depth_bias_mps / speed_mps
        hold = math.asin(_clamp(hold, 0.9)) if sine else _clamp(hold, 0.9)
        to_take_out = (hold - self.theta_rad) * (1.0 if err > 0.0 else -1.0)
        if to_take_out <= 0.0:
            return 0.0
        return self.cfg.braking_heave_m_per_radian * to_take_out * math.cos(self.theta_rad)

    def current(self) -> Reference:
        """``r(k)``."""
        return Reference(self.q_radps, self.theta_rad, self.z_m)

    def advance(
        self,
        target_depth_m: float,
        speed_mps: float,
        dt_s: float,
        depth_bias_mps: float = 0.0,
        pitch_accel_limit_radps2: float = math.inf,
        pitch_limit_rad: float = math.inf,
        depth_error_m: float = 0.0,
    ) -> Reference:
        """Move to ``r(k+1)`` toward ``target_depth_m`` and return it.

        ``depth_bias_mps`` is the estimated vertical drift ``w_b`` of the model
        ``z_dot = -u0*theta + w_b``: the reference pitch compensates it, so the
        reference stays a trajectory of the (disturbed) model.
        ``pitch_accel_limit_radps2`` and ``pitch_limit_rad`` tighten the configured
        limits (the controller passes what the current model's fin authority allows).
        ``depth_error_m`` (``z - z_r``, vehicle minus reference) pulls the reference back
        toward a vehicle that cannot keep up (a closed-loop reference model): while the
        vehicle lags the reference on its way to the target, the commanded depth rate
        is cut by ``k_pull*|z - z_r|`` (never reversed), so it is not asked to chase a
        reference that runs away from it. A vehicle pushed past the reference (a
        disturbance) does not move the reference.
        """
        c = self.cfg
        sine = c.sine_kinematics
        lim_angle = min(c.theta_max_rad, pitch_limit_rad)
        # linear kinematics: theta_r itself is bounded by sin(limit) (so -u0*theta_r reaches
        # u0*sin(limit)); sine kinematics: theta_r is bounded by the limit angle
        lim = lim_angle if sine else math.sin(lim_angle)
        acc = min(c.pitch_accel_max_radps2, pitch_accel_limit_radps2)
        v_lim = speed_mps * math.sin(lim_angle)
        err = target_depth_m - self.z_m
        v_des = err / c.depth_time_constant_s
        if c.braking_pitch_rate_radps > 0.0:  # stop where the pitch-out can stop it
            # the distance left once the pitch follower (lag 2/w) has caught up
            climb_r = math.sin(self.theta_rad) if sine else self.theta_rad
            v_r = abs(depth_bias_mps - speed_mps * climb_r)
            left = max(0.0, abs(err) - v_r * 2.0 / c.pitch_bandwidth_radps)
            if c.braking_heave_m_per_radian > 0.0:  # the depth the pull-out's heave will add
                left = max(0.0, left - self._heave_lead(err, speed_mps, depth_bias_mps, sine))
            # at another speed than the reference one the pitch-out is scaled: slower (and
            # with more heave lag) on a slow vehicle, whose fin has less authority
            ratio = speed_mps / c.braking_reference_speed_mps
            q_b = c.braking_pitch_rate_radps * ratio**c.braking_speed_exponent
            # the pitch-out is no faster than q_r may turn (GovernorConfig keeps the
            # configured braking rate within the rate limit; a faster vehicle scales it up)
            q_b = min(q_b, c.pitch_rate_max_radps)
            # and it takes q_b/acc to reach that rate: what that takes beyond the
            # follower's own rise time 1/w, the vehicle covers at half its rate more
            # (the configured limit: the model's fin authority tightens acc further, and
            # the braking rate's speed scaling already allows for that)
            ramp_s = max(0.0, q_b / c.pitch_accel_max_radps2 - 1.0 / c.pitch_bandwidth_radps)
            left = max(0.0, left - 0.5 * v_r * ramp_s)
            brake = math.sqrt(2.0 * speed_mps * q_b * left)
            v_des = _clamp(v_des, brake)
        wanted = v_des
        if c.drift_in_rate_limit:  # the pitch limit bounds -u0*theta, the drift comes on top
            v_des = min(max(v_des, depth_bias_mps - v_lim), depth_bias_mps + v_lim)
        else:
            v_des = _clamp(v_des, v_lim)
        self.cruising = v_des != wanted  # the rate limit, not braking or the approach, binds
        if v_des * depth_error_m < 0.0:  # the vehicle lags the reference on its way
            slow = abs(v_des) - c.tracking_feedback_per_s * abs(depth_error_m)
            v_des = math.copysign(max(0.0, slow), v_des)
        if sine:
            theta_cmd = math.asin(_clamp((depth_bias_mps - v_des) / speed_mps, math.sin(lim)))
        else:
            theta_cmd = _clamp((depth_bias_mps - v_des) / speed_mps, lim)
        w = c.pitch_bandwidth_radps
        qdot = w * w * (theta_cmd - self.theta_rad) - 2.0 * w * self.q_radps
        qdot = _clamp(qdot, acc)
        climb = math.sin(self.theta_rad) if sine else self.theta_rad
        z_next = self.z_m + dt_s * (depth_bias_mps - speed_mps * climb)
        theta_next = self.theta_rad + dt_s * self.q_radps
        q_next = _clamp(self.q_radps + dt_s * qdot, c.pitch_rate_max_radps)
        # theta_r may not leave the pitch limit (q is then cut to stay consistent); seeded
        # outside it (a start mid-manoeuvre), it may only come back.
        bound = max(lim, abs(self.theta_rad))
        if abs(theta_next) > bound:
            theta_next = _clamp(theta_next, bound)
            q_next = 0.0 if q_next * theta_next > 0.0 else q_next
        elif abs(theta_next) > lim and q_next * theta_next > 0.0:
            q_next = 0.0
        self.z_m, self.theta_rad, self.q_radps = z_next, theta_next, q_next
        return Reference(q_next, theta_next, z_next)
