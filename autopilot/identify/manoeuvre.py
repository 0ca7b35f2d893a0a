"""The identification manoeuvre: a small state machine on top of the depth hold.

Phases: ``descend`` (the controller takes the vehicle to the identification depth and
holds it until it has stayed within ``settle_band_m`` for ``settle_s``), ``excite`` (a
3-2-1-1 input added to the controller's fin command, ``repetitions`` times with the sign
alternating, each followed by ``gap_s`` of plain hold), then ``done``. The excitation is
cut at once (``recover``: plain hold until settled again, then the interrupted sequence
is flown again at half the amplitude) when the pitch leaves ``pitch_limit_rad`` or the
depth leaves ``depth_band_m`` around the target; a vehicle that cannot be kept inside
even at ``min_amplitude_rad`` ends ``aborted``. So does any tick the service did not
control (a failsafe: stale or lost data, the envelope, a command that could not be sent)
or a stern plane the authority monitor calls ``lost``: identification never runs blind.

Pure: :meth:`Manoeuvre.update` takes one tick's time, depth, pitch and the service's
mode; :attr:`Manoeuvre.excitation_rad` is what the next tick adds to the fin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The 3-2-1-1 sequence: (length in base pulses, sign).
SEQUENCE_3211: tuple[tuple[int, float], ...] = ((3, 1.0), (2, -1.0), (1, 1.0), (1, -1.0))


@dataclass(frozen=True)
class ManoeuvreConfig:
    """Where and how hard the manoeuvre excites (defaults: :func:`design`)."""

    depth_m: float
    amplitude_rad: float
    pulse_s: float
    pitch_limit_rad: float
    depth_band_m: float
    repetitions: int = 6
    gap_s: float = 6.0
    settle_band_m: float = 0.25
    settle_s: float = 6.0
    min_amplitude_rad: float = math.radians(0.5)
    descend_timeout_s: float = 180.0
    open_loop: bool = False
    depth_step_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude_rad", "pulse_s", "pitch_limit_rad", "depth_band_m", "gap_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"manoeuvre {name} must be a positive number, got {v!r}")
        if self.repetitions < 1:
            raise ValueError("manoeuvre repetitions must be at least 1")
        if self.settle_band_m >= self.depth_band_m:
            raise ValueError("manoeuvre settle_band_m must be inside depth_band_m")

    @property
    def sequence_s(self) -> float:
        """Length of one 3-2-1-1 sequence."""
        return self.pulse_s * sum(n for n, _ in SEQUENCE_3211)

    @property
    def excite_s(self) -> float:
        """Length of the excitation phase when nothing interrupts it."""
        return self.repetitions * (self.sequence_s + self.gap_s)


def design(
    *,
    depth_m: float,
    alpha_th: float,
    beta: float,
    fin_limit_rad: float,
    pitch_limit_rad: float,
    depth_band_m: float,
    repetitions: int = 6,
) -> ManoeuvreConfig:
    """Amplitude and pulse from the configured model, not tuned per vehicle.

    The amplitude puts the model's static pitch response ``|beta/alpha_th| A`` at a third
    of the pitch limit (kept within 0.5 deg .. a third of the fin limit); the base pulse is
    ``1/omega_n``, ``omega_n = sqrt(|alpha_th|)`` the pitch mode, so the 3-2-1-1 spans
    ``omega_n/3 .. 3 omega_n`` (within 0.5 .. 2 s).
    """
    gain = abs(beta / alpha_th) if alpha_th != 0.0 else math.inf
    amp = pitch_limit_rad / 6.0 / gain if math.isfinite(gain) and gain > 0 else 0.0
    amp = min(max(amp, math.radians(0.5)), fin_limit_rad / 3.0)
    wn = math.sqrt(abs(alpha_th)) if alpha_th != 0.0 else 1.0
    pulse = min(max(1.0 / wn, 0.5), 2.0)
    return ManoeuvreConfig(
        depth_m=depth_m,
        amplitude_rad=amp,
        pulse_s=pulse,
        pitch_limit_rad=pitch_limit_rad,
        depth_band_m=depth_band_m,
        repetitions=repetitions,
    )


@dataclass(frozen=True)
class Window:
    """One flown 3-2-1-1 sequence and its gap: [start, end) in tick time, and its amplitude."""

    start_s: float
    end_s: float
    amplitude_rad: float


class Manoeuvre:
    """The state machine (module docstring)."""

    def __init__(self, cfg: ManoeuvreConfig) -> None:
        self.cfg = cfg
        self.phase = "descend"
        self.reason = ""
        self.excitation_rad = 0.0
        self.windows: list[Window] = []
        self.interruptions = 0
        self.amplitude_rad = cfg.amplitude_rad
        self.max_abs_pitch_rad = 0.0  # while exciting (the sequence and its gap)
        self.max_depth_error_m = 0.0
        self._t0: float | None = None
        self._settled_since: float | None = None
        self._seq_start = math.nan
        self._rep = 0
        self._t_in = math.inf

    @property
    def open_loop(self) -> bool:
        """The fin is held at its trim (plus the input) while a sequence is flown."""
        return (self.cfg.open_loop and self.phase == "excite"
                and self._t_in < self.cfg.sequence_s)  # fmt: skip

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "aborted")

    def _abort(self, why: str) -> None:
        self.phase, self.reason, self.excitation_rad = "aborted", why, 0.0

    def update(self, t_s: float, depth_m: float, pitch_rad: float, mode: str,
               authority_lost: bool = False) -> None:  # fmt: skip
        """Advance on one tick's record: its time, measured depth and pitch, service mode."""
        if self.finished:
            return
        cfg = self.cfg
        if self._t0 is None:
            self._t0 = t_s
        if authority_lost:
            self._abort("the stern-plane authority monitor says lost")
            return
        if mode != "control" or not (math.isfinite(depth_m) and math.isfinite(pitch_rad)):
            if self.phase == "descend" and mode == "failsafe" and self._settled_since is None \
                    and not self.windows and t_s - self._t0 < 10.0:  # fmt: skip
                return  # the service's own start (no depth reference yet): not a loss
            self._abort(f"the service was not in control ({mode}) at t = {t_s:.2f} s, {self.phase}")
            return
        err = depth_m - cfg.depth_m
        if self.phase == "descend":
            if t_s - self._t0 > cfg.descend_timeout_s:
                self._abort(f"not settled at {cfg.depth_m:g} m within {cfg.descend_timeout_s:g} s")
                return
            if self._settled(t_s, err):
                self._start_sequence(t_s)
            return
        if self.phase == "recover":
            if self._settled(t_s, err):
                self._start_sequence(t_s)
            return
        # excite
        self.max_abs_pitch_rad = max(self.max_abs_pitch_rad, abs(pitch_rad))
        self.max_depth_error_m = max(self.max_depth_error_m, abs(err))
        if abs(pitch_rad) > cfg.pitch_limit_rad or abs(err) > cfg.depth_band_m:
            self.interruptions += 1
            self.excitation_rad = 0.0
            self.amplitude_rad *= 0.5
            if self.amplitude_rad < cfg.min_amplitude_rad:
                least = math.degrees(cfg.min_amplitude_rad)
                self._abort(f"the vehicle leaves the envelope even at {least:g} deg of input")
                return
            self.phase, self._settled_since = "recover", None
            return
        k = t_s - self._seq_start
        if k >= cfg.sequence_s + cfg.gap_s:
            self.windows.append(Window(self._seq_start, t_s, self.amplitude_rad))
            self._rep += 1
            if self._rep >= cfg.repetitions:
                self.phase, self.excitation_rad = "done", 0.0
                return
            self._seq_start = t_s
            k = 0.0
        self._t_in = k
        self.excitation_rad = self._input(k)

    @property
    def target_offset_m(self) -> float:
        """Added to the hold's target while exciting: a depth step per repetition, its sign
        alternating, so the heave is not tied to the pitch as in a level hold."""
        if self.phase != "excite":
            return 0.0
        return self.cfg.depth_step_m * (1.0 if self._rep % 2 == 0 else -1.0)

    def _settled(self, t_s: float, err: float) -> bool:
        if abs(err) > self.cfg.settle_band_m:
            self._settled_since = None
            return False
        if self._settled_since is None:
            self._settled_since = t_s
        return t_s - self._settled_since >= self.cfg.settle_s

    def _start_sequence(self, t_s: float) -> None:
        self.phase, self._seq_start, self._t_in = "excite", t_s, 0.0
        self.excitation_rad = self._input(0.0)

    def _input(self, k_s: float) -> float:
        """The 3-2-1-1 at ``k_s`` into the sequence (0 in the gap), sign by repetition."""
        sign = 1.0 if self._rep % 2 == 0 else -1.0
        edge = 0.0
        for n, s in SEQUENCE_3211:
            edge += n * self.cfg.pulse_s
            if k_s < edge:
                return sign * s * self.amplitude_rad
        return 0.0
