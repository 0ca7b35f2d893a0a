"""Tick clocks: when the control tick runs and what ``dt`` it hands the controller.

The controller never reads a clock; the tick loop asks a :class:`Clock` for the next
:class:`Tick` and passes ``tick.dt_s`` on. :class:`WallClock` ticks in real time on
absolute deadlines (slewed to fall just after the vehicle's telemetry; missed deadlines
skipped and counted). :class:`VehicleClock` ticks in lockstep with the SITL on each
``SYSTEM_TIME`` frame that continues the vehicle's timeline (:class:`Timeline`), runs a
due tick inside the frame's callback, still ticks after ``timeout_s`` without frames so
the elevator can go safe, and holds the first frame's tick for the start-up reads so a
lockstep run does not depend on how fast the processes started.
The rules in full: docs/service.md "Tick clocks and telemetry decoding", design §3, §6.4.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class Tick:
    """One control tick."""

    index: int
    t_s: float  # tick time: vehicle time (vehicle clock) or monotonic since start (wall)
    dt_s: float  # period handed to the controller
    lateness_s: float  # wall: start - deadline; vehicle: start - frame arrival
    missed: int = 0  # deadlines skipped just before this tick
    vehicle_ms: int | None = None
    timed_out: bool = False  # vehicle clock: no frame within the timeout
    deadline_s: float | None = None  # wall clock: the monotonic deadline this tick served


ALIGN_GAIN = 0.1  # fraction of the phase error corrected per tick
ALIGN_MAX_STEP = 0.01  # at most 1 % of a period per tick (dt stays within 1 % of nominal)


def align_step(
    age_at_deadline_s: float, period_s: float, margin_s: float, gain: float, max_step_s: float
) -> float:
    """Phase correction (s, add to the deadlines) so they fall ``margin_s`` after telemetry.

    ``age_at_deadline_s`` is how old the newest sample was at the last deadline. Too old:
    move earlier; arrived within the margin (or just after the previous deadline, i.e. the
    age is close to a period): move later. Low gain and a per-tick limit filter arrival
    jitter and keep every tick interval within ``max_step_s`` of the period.
    """
    err = age_at_deadline_s - margin_s
    if err > period_s / 2:
        err -= period_s
    return -max(-max_step_s, min(max_step_s, gain * err))


class Clock(Protocol):
    """Source of ticks."""

    period_s: float
    stats: Counter[str]

    async def next_tick(self) -> Tick:
        """Wait for, and describe, the next tick."""


class WallClock:
    """Real-time ticks against absolute deadlines ``t0 + k*T``."""

    def __init__(
        self,
        period_s: float,
        fine_wait_s: float = 0.0005,
        now: Callable[[], float] = time.monotonic,
        coarse_sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
        fine_sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if period_s <= 0:
            raise ValueError(f"tick period must be positive, got {period_s}")
        self.period_s = period_s
        self.fine_wait_s = fine_wait_s
        self._now = now
        self._coarse_sleep = coarse_sleep
        self._fine_sleep = fine_sleep
        self._t0: float | None = None
        self._k = 0
        self._offset_s = 0.0  # phase slewed so far (telemetry alignment)
        self.stats: Counter[str] = Counter()

    def deadline(self, k: int) -> float:
        """Monotonic time at which tick ``k`` is due."""
        assert self._t0 is not None
        return self._t0 + k * self.period_s + self._offset_s

    def slew(self, delta_s: float) -> None:
        """Shift every later deadline by ``delta_s`` (small: a phase adjustment)."""
        self._offset_s += delta_s

    def align(self, tick: Tick, rx_s: float | None, margin_s: float) -> None:
        """Slew the tick phase towards ``margin_s`` after the attitude arrivals (``rx_s``,
        the newest sample's arrival): a fraction ``ALIGN_GAIN`` of the phase error per
        tick, at most ``ALIGN_MAX_STEP`` of a period (dt stays within 1 % of nominal)."""
        if tick.deadline_s is None or rx_s is None:
            return
        age = tick.deadline_s - rx_s
        period = self.period_s
        if not 0.0 <= age < 1.5 * period:
            return  # no periodic attitude stream to align to right now
        self.slew(align_step(age, period, margin_s, ALIGN_GAIN, ALIGN_MAX_STEP * period))

    async def next_tick(self) -> Tick:
        if self._t0 is None:
            self._t0 = self._now()
        elif self._now() > self.deadline(self._k):
            # The previous tick's work (or the loop) ran past this deadline.
            self.stats["overruns"] += 1
        deadline = self.deadline(self._k)
        remaining = deadline - self._now()
        if remaining > self.fine_wait_s:
            await self._coarse_sleep(remaining - self.fine_wait_s)
            remaining = deadline - self._now()
        if remaining > 0:
            self._fine_sleep(remaining)
        start = self._now()
        lateness = start - deadline
        missed = int(lateness // self.period_s) if lateness >= self.period_s else 0
        if missed:
            self.stats["missed_ticks"] += missed
            self._k += missed
            lateness = start - self.deadline(self._k)
        tick = Tick(
            index=self._k,
            t_s=start - self._t0,
            dt_s=self.period_s * (1 + missed),
            lateness_s=lateness,
            missed=missed,
            deadline_s=self.deadline(self._k),
        )
        self._k += 1
        self.stats["ticks"] += 1
        return tick


# A frame whose time is not ahead of the last one, or further ahead than this (or four
# periods, when longer), breaks the vehicle's timeline: it is held, and the timeline moves
# only when the stream's next time continues it (Timeline.feed).
CONTINUITY_MS = 1000
# ... and only once the timeline itself has been silent for this many periods: a vehicle's
# own times stop while it restarts or while its link is down, whereas replayed or
# reordered times arrive between its ongoing ones (two old neighbours replayed back to
# back continue each other, and are no restart).
QUIET_PERIODS = 4
# Held runs followed at once (the newest kept): forged times between a restarting
# vehicle's messages do not break the run its messages make.
MAX_RUNS = 16


class Timeline:
    """The continuity of one stream of vehicle times (``time_boot_ms``), one message every
    ``period_ms``: the one rule for what a vehicle restart is (the lockstep clock's frames
    and the telemetry's stamps both use it).

    :meth:`feed` returns ``"first"``, ``"continues"`` (ahead of the last time by at most
    :attr:`continuity_ms`), ``"held"`` (anything else: a time going back, a duplicate, a
    jump far ahead; held, not believed), ``"back"`` or ``"jump"``: the stream's next time
    continued a held one (:meth:`_confirms`) after the timeline had been silent for
    :attr:`quiet_s`, so the vehicle's time really went back (a restart) or jumped ahead (a
    return after a gap). Held times form runs (up to :data:`MAX_RUNS` at once, so forged
    times in between do not break a real run); a time that continues the timeline drops
    them all. A replayed, reordered or forged time never confirms itself, replayed
    neighbours among the vehicle's ongoing times are no restart, and a real restart
    costs one message.
    """

    def __init__(self, period_ms: float) -> None:
        self.period_ms = period_ms
        self.continuity_ms = max(CONTINUITY_MS, 4.0 * period_ms)
        self.quiet_s = QUIET_PERIODS * period_ms / 1000.0
        self.last_ms: int | None = None
        self.last_rx_s: float | None = None  # when the timeline was last continued
        self.step_ms: float = period_ms  # the last step between two times of the timeline
        # The runs of held times, each as its newest time.
        self._runs: list[int] = []

    def feed(self, vehicle_ms: int, t_rx_s: float) -> str:
        """Judge the stream's next time, arrived at monotonic ``t_rx_s`` (see the class);
        the timeline moves on unless held."""
        last = self.last_ms
        runs = self._runs
        if last is not None and not self._continues(last, vehicle_ms):
            i = next((i for i, tail in enumerate(runs) if self._confirms(tail, vehicle_ms)), -1)
            if i < 0:
                if vehicle_ms not in runs:  # a repeated time is no new run
                    if len(runs) == MAX_RUNS:
                        del runs[0]
                    runs.append(vehicle_ms)
                return "held"
            assert self.last_rx_s is not None
            if t_rx_s - self.last_rx_s < self.quiet_s:
                runs[i] = vehicle_ms  # the run goes on; the timeline is not silent yet
                return "held"
            verdict = "back" if vehicle_ms < last else "jump"
            last = runs[i]
        else:
            verdict = "first" if last is None else "continues"
        runs.clear()
        if last is not None:
            self.step_ms = vehicle_ms - last
        self.last_ms = vehicle_ms
        self.last_rx_s = t_rx_s
        return verdict

    def _continues(self, last_ms: int, vehicle_ms: int) -> bool:
        """Whether ``vehicle_ms`` continues a timeline whose last time was ``last_ms``."""
        return 0 < vehicle_ms - last_ms <= self.continuity_ms

    def _confirms(self, held_ms: int, vehicle_ms: int) -> bool:
        """Whether ``vehicle_ms`` is the stream's next time after the held one: at least
        half a period after it (what comes sooner is no step: forged neighbours such as 0
        and 1 ms), at most two periods (or 1.5 of the stream's own step when longer): two
        replayed times seconds apart make no timeline."""
        step = vehicle_ms - held_ms
        return self.period_ms / 2 <= step <= max(2.0 * self.period_ms, 1.5 * self.step_ms)


class VehicleClock:
    """Lockstep ticks on the vehicle's frames (SYSTEM_TIME terminates each SITL frame).

    A tick is due only for a frame that continues the vehicle's :class:`Timeline`. A frame
    the timeline holds is not ticked (``frames_held``): a replayed or reordered frame, a
    forged time, or the first frame of a real vehicle restart or of a return after a gap.
    The vehicle's next frame confirms it (a restart: ``time_backwards``; a gap:
    ``time_jumps``) once the vehicle's frames have been silent a while (in lockstep the
    held frame waits for the link-timeout tick anyway) and ticks. Why: in lockstep each
    command releases the vehicle's next frame, so a tick for a frame that is not the
    vehicle's latest puts one more frame in flight for good (the commands then lag the
    vehicle by that many frames, and the loop goes unstable); and a replayed frame must
    not re-anchor the ticks in the past. A real restart costs one frame.
    """

    def __init__(
        self,
        period_s: float,
        timeout_s: float,
        on_mismatch: Callable[[int, float], None] | None = None,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period_s = period_s
        self.period_ms = period_s * 1000.0
        self.timeout_s = timeout_s
        self.on_mismatch = on_mismatch
        self._now = now
        self._due = asyncio.Event()
        self._frame: tuple[int, float] | None = None  # (time_boot_ms, arrival) of the due frame
        self.timeline = Timeline(self.period_ms)  # the frames' vehicle times
        self._next_deadline_ms: float | None = None
        self._last_tick_ms: int | None = None
        self._last_tick_wall: float | None = None
        self._reported_step: int | None = None
        self._k = 0
        self.stats: Counter[str] = Counter()
        # Run a due frame's tick right in on_frame; returns False to hand that tick to
        # next_tick instead (the service's stall test hook). None: next_tick runs every tick.
        self.on_due: Callable[[Tick], bool] | None = None
        self._error: BaseException | None = None  # raised by an immediate tick
        # Set before the first frame's tick runs (see the module docstring); None: no gate.
        self.start_gate: asyncio.Event | None = None

    def on_frame(self, vehicle_ms: int, t_rx_s: float) -> None:
        """A frame ended at vehicle time ``vehicle_ms``; it arrived at monotonic ``t_rx_s``."""
        self.stats["frames"] += 1
        verdict = self.timeline.feed(vehicle_ms, t_rx_s)
        if verdict == "held":
            self.stats["frames_held"] += 1  # not a tick: see the class docstring
            return
        if verdict in ("back", "jump"):  # confirmed: a restart, or a return after a gap
            self.stats["time_backwards" if verdict == "back" else "time_jumps"] += 1
            self._next_deadline_ms = None  # re-anchor
        if verdict != "first":
            step = round(self.timeline.step_ms)
            if abs(step - self.period_ms) > max(1.5, 0.1 * self.period_ms):
                self.stats["period_mismatch"] += 1
                if step != self._reported_step and self.on_mismatch is not None:
                    self._reported_step = step
                    self.on_mismatch(step, self.period_ms)
        if self._next_deadline_ms is None or vehicle_ms >= self._next_deadline_ms - (
            self.period_ms / 2
        ):
            self._next_deadline_ms = vehicle_ms + self.period_ms
            # the first frame's tick waits for the start gate: next_tick's, not run here
            on_due = self.on_due if self.start_gate is None else None
            if on_due is not None and self._frame is None and self._error is None:
                tick = self._frame_tick(vehicle_ms, t_rx_s)
                try:  # the tick runs here, in the frame's callback: no event-loop pass
                    if on_due(tick):
                        return
                except BaseException as exc:  # handed to next_tick, which raises it
                    self._error = exc
                    self._due.set()
                    return
                self._k -= 1  # not run here: next_tick hands out the same tick
                self.stats["ticks"] -= 1
            if self._frame is not None:
                self.stats["frames_coalesced"] += 1  # the tick had not consumed the last one
            self._frame = (vehicle_ms, t_rx_s)
            self._due.set()
        else:
            self.stats["frames_early"] += 1

    def _frame_tick(self, vehicle_ms: int, t_rx_s: float) -> Tick:
        now = self._now()
        self._last_tick_ms = vehicle_ms
        self._last_tick_wall = now
        tick = Tick(
            self._k, vehicle_ms / 1000.0, self.period_s, now - t_rx_s, vehicle_ms=vehicle_ms
        )
        self._k += 1
        self.stats["ticks"] += 1
        return tick

    async def _pass_gate(self) -> None:
        """Wait (at most half the timeout) for :attr:`start_gate`, then drop it."""
        gate, self.start_gate = self.start_gate, None
        assert gate is not None
        try:
            async with asyncio.timeout(self.timeout_s / 2):
                await gate.wait()
        except TimeoutError:
            self.stats["start_gate_timeouts"] += 1

    async def next_tick(self) -> Tick:
        start = self._now()
        while True:
            # The timeout runs from this wait's start or from the newest immediate tick
            # (on_due), whichever is later: immediate ticks do not wake this task.
            last = max(start, self._last_tick_wall or start)
            left = last + self.timeout_s - self._now()
            if left <= 0 and not self._due.is_set():
                break
            try:
                # asyncio.timeout, not wait_for: wait_for wraps the wait in a new Task each
                # tick (Python 3.11), two more event-loop passes between frame and tick.
                async with asyncio.timeout(max(left, 0.0)):
                    await self._due.wait()
            except TimeoutError:
                continue  # re-check: an immediate tick may have moved the timeout on
            self._due.clear()
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            if self._frame is not None:
                if self.start_gate is not None:  # the first frame: the start-up gate
                    await self._pass_gate()
                vehicle_ms, t_rx = self._frame
                self._frame = None
                return self._frame_tick(vehicle_ms, t_rx)
        # No frame within timeout_s of wall time: tick anyway, so the service goes safe.
        self.stats["timeouts"] += 1
        now = self._now()
        base_ms = self._last_tick_ms or 0
        since = now - self._last_tick_wall if self._last_tick_wall is not None else 0.0
        self._last_tick_wall = now
        tick = Tick(self._k, base_ms / 1000.0 + since, self.period_s, 0.0, timed_out=True)
        self._last_tick_ms = round(tick.t_s * 1000.0)
        self._k += 1
        return tick
