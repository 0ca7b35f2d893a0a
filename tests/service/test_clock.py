"""Tick clocks on a fake time base: absolute deadlines, missed ticks, overruns, lockstep."""

from __future__ import annotations

import asyncio
import itertools
import random
from collections import Counter

import pytest

from autopilot.clock import Timeline, VehicleClock, WallClock


class FakeTime:
    """A monotonic clock that advances only when a sleep is requested (or work is simulated)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.coarse: list[float] = []
        self.fine: list[float] = []

    def now(self) -> float:
        return self.t

    async def coarse_sleep(self, dt: float) -> None:
        self.coarse.append(dt)
        self.t += dt + 0.0004  # asyncio wakes a little late

    def fine_sleep(self, dt: float) -> None:
        self.fine.append(dt)
        self.t += dt


def _clock(ft: FakeTime, period: float = 0.02) -> WallClock:
    return WallClock(period, 0.0025, ft.now, ft.coarse_sleep, ft.fine_sleep)


def test_deadlines_are_absolute_so_work_does_not_accumulate_drift() -> None:
    ft = FakeTime()
    clock = _clock(ft)

    async def main() -> list:
        ticks = []
        for _ in range(50):
            ticks.append(await clock.next_tick())
            ft.t += 0.007  # 7 ms of work every tick
        return ticks

    ticks = asyncio.run(main())
    starts = [t.t_s for t in ticks]
    assert starts[-1] == pytest.approx(49 * 0.02, abs=1e-9)  # no drift after 49 periods
    assert all(t.lateness_s == pytest.approx(0.0, abs=1e-9) for t in ticks)
    assert clock.stats["missed_ticks"] == 0 and clock.stats["overruns"] == 0
    # the wait is coarse to 2.5 ms before the deadline, then a precise short sleep
    assert ft.fine and all(dt <= 0.0025 + 1e-9 for dt in ft.fine)


def test_a_long_stall_skips_missed_deadlines_and_counts_them() -> None:
    ft = FakeTime()
    clock = _clock(ft)

    async def main() -> list:
        out = [await clock.next_tick()]
        ft.t += 0.095  # stalled for almost 5 periods
        out.append(await clock.next_tick())
        out.append(await clock.next_tick())
        return out

    _t0, t1, t2 = asyncio.run(main())
    assert t1.missed == 3 and t1.index == 4  # deadlines 1-3 skipped, tick 4 runs late
    assert t1.dt_s == pytest.approx(4 * 0.02)
    assert 0.0 <= t1.lateness_s < 0.02
    assert t2.index == 5 and t2.missed == 0
    assert clock.stats["missed_ticks"] == 3 and clock.stats["overruns"] == 1


def test_vehicle_clock_ticks_once_per_frame_with_vehicle_time() -> None:
    async def main() -> None:
        mismatches: list = []
        clock = VehicleClock(0.05, 1.0, on_mismatch=lambda s, p: mismatches.append((s, p)))
        for ms in (1000, 1050, 1100):
            clock.on_frame(ms, 0.0)
            tick = await clock.next_tick()
            assert tick.vehicle_ms == ms and tick.t_s == ms / 1000 and tick.dt_s == 0.05
            assert not tick.timed_out
        assert mismatches == []
        clock.on_frame(1200, 0.0)  # a 100 ms step: the SITL's frame rate is not our tick rate
        await clock.next_tick()
        assert mismatches == [(100, 50.0)]
        clock.on_frame(1220, 0.0)  # early frame: not a tick
        assert clock.stats["frames_early"] == 1

    asyncio.run(main())


def test_vehicle_clock_still_ticks_when_frames_stop() -> None:
    async def main() -> None:
        clock = VehicleClock(0.05, 0.05)
        clock.on_frame(500, 0.0)
        first = await clock.next_tick()
        silent = await clock.next_tick()  # no frame: times out, so the service can go safe
        assert not first.timed_out and silent.timed_out
        assert silent.t_s >= first.t_s
        assert clock.stats["timeouts"] == 1

    asyncio.run(main())


def test_vehicle_clock_reanchors_after_a_vehicle_restart_from_its_second_frame() -> None:
    """The first frame of a new boot goes back in time, as a replayed frame would: it is
    held; the next one continues it after the old frames fell silent (in lockstep the
    held frame waits for a link-timeout tick), confirms the restart and ticks."""
    clock = VehicleClock(0.05, 0.5)
    ran: list[int | None] = []
    clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
    clock.on_frame(90_000, 10.0)
    clock.on_frame(50, 12.0)  # the vehicle restarted: two seconds without frames
    assert ran == [90_000] and clock.stats["frames_held"] == 1
    clock.on_frame(100, 12.5)
    clock.on_frame(150, 12.51)
    assert ran == [90_000, 100, 150] and clock.stats["time_backwards"] == 1


def test_replayed_neighbouring_frames_among_the_vehicles_are_no_restart() -> None:
    """Two old frames replayed back to back continue each other, but the vehicle's own
    frames keep arriving: neither moves the timeline back and no vehicle frame is held."""
    clock = VehicleClock(0.05, 0.5)
    ran: list[int | None] = []
    clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
    t = itertools.count(10.0, 0.01)
    for ms in (20_000, 20_050, 17_000, 17_050, 17_100, 20_100, 16_000, 16_050, 20_150):
        clock.on_frame(ms, next(t))
    assert ran == [20_000, 20_050, 20_100, 20_150]
    assert clock.stats["frames_held"] == 5 and clock.stats["time_backwards"] == 0


def test_a_restart_is_confirmed_through_forged_times_between_its_messages() -> None:
    """Forged or replayed times arriving between a restarted vehicle's messages do not
    break the run its messages make: the restart is still confirmed by its second."""
    line = Timeline(50.0)
    assert line.feed(90_000, 0.0) == "first"
    verdicts = []
    for k, ms in enumerate((50, 100, 150)):
        verdicts.append(line.feed(ms, 5.0 + k * 0.05))
        for forged in (4_000_000_000, 89_950, 2**31, 50):  # 50: a duplicate
            assert line.feed(forged, 5.0 + k * 0.05) == "held"
    assert verdicts == ["held", "back", "continues"]


def test_vehicle_times_are_never_held_under_a_storm_of_replayed_and_forged_times() -> None:
    """The fuzz test's storm offline: between the vehicle's times (one per 5 ms here, a
    lockstep run as fast as it goes) come replays of its last 64 times, in any order and
    often back to back, and forged times. Every vehicle time continues the timeline;
    nothing is taken for a restart or a gap."""
    rng = random.Random(20261213)
    for per_frame in (5, 22, 60):
        line = Timeline(50.0)
        genuine: list[int] = []
        verdicts: Counter[str] = Counter()
        for k, ms in enumerate(range(10_000, 10_000 + 50 * 3000, 50)):
            t = k * 0.005
            assert line.feed(ms, t) in ("first", "continues"), (per_frame, ms)
            genuine = [*genuine[-63:], ms]
            for _ in range(per_frame):
                pick = rng.random()
                if pick < 0.5:
                    forged = rng.choice(genuine)  # a replay, latest or older
                elif pick < 0.9:
                    forged = rng.randrange(2**32)
                else:
                    forged = rng.choice((0, 1, 2**31 - 1, 2**31, 2**32 - 1))
                verdicts[line.feed(forged, t)] += 1
        assert verdicts["back"] == verdicts["jump"] == 0, (per_frame, verdicts)
        assert verdicts["held"] == per_frame * 3000, (per_frame, verdicts)


def test_a_replayed_or_forged_frame_time_is_not_a_tick() -> None:
    """Lockstep answers each frame with one command, and each command releases the next
    frame: a tick for a replayed (older) frame or a forged time far ahead would put one
    more frame in flight for good. Only frames that continue the timeline tick."""
    clock = VehicleClock(0.05, 1.0)
    ran: list[int | None] = []
    clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
    genuine = iter(range(885_000, 900_000, 50))
    clock.on_frame(next(genuine), 0.0)
    for forged in (879_000, 885_000, 2**31, 0, 4_000_000_000, 884_950, 1, 2**31 - 1, 2**31):
        clock.on_frame(forged, 0.0)  # back, a duplicate, far ahead, a "reboot" to 0 ...
        clock.on_frame(next(genuine), 0.0)  # ... each followed by the vehicle's next frame
    clock.on_frame(2**31 - 1, 0.0)  # forged neighbours (1 ms apart) make no timeline either
    clock.on_frame(2**31, 0.0)
    clock.on_frame(next(genuine), 0.0)
    assert ran == list(range(885_000, 885_550, 50))
    assert clock.stats["frames_held"] == 11
    assert clock.stats["time_backwards"] == clock.stats["time_jumps"] == 0


def test_a_gap_in_the_vehicle_time_is_confirmed_by_the_next_frame() -> None:
    """A return after a long gap (a link loss in lockstep) jumps ahead: held, then the
    next frame continues it and ticks (the ticks follow the new time)."""
    clock = VehicleClock(0.05, 1.0)
    ran: list[int | None] = []
    clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
    for ms, t in ((1000, 1.0), (1050, 1.05), (4050, 4.05), (4100, 4.1), (4150, 4.15)):
        clock.on_frame(ms, t)
    assert ran == [1000, 1050, 4100, 4150]
    assert clock.stats["time_jumps"] == 1 and clock.stats["frames_held"] == 1


def test_phase_alignment_steps_earlier_when_too_old_later_when_too_close() -> None:
    from autopilot.clock import align_step

    t, m = 0.02, 0.002
    assert align_step(0.010, t, m, 0.1, 0.0002) == pytest.approx(-0.0002)  # too old: earlier
    assert align_step(0.0025, t, m, 0.1, 0.0002) == pytest.approx(-0.00005)
    assert align_step(0.0015, t, m, 0.1, 0.0002) == pytest.approx(0.00005)  # too close: later
    assert align_step(0.0195, t, m, 0.1, 0.0002) == pytest.approx(0.0002)  # just missed: later


def test_deadlines_converge_to_just_after_periodic_telemetry() -> None:
    from autopilot.clock import align_step

    ft = FakeTime()
    period, margin = 0.02, 0.002
    clock = WallClock(period, 0.0005, ft.now, ft.coarse_sleep, ft.fine_sleep)
    first_arrival = ft.t + 0.0137  # telemetry on its own 50 Hz clock, unknown phase

    async def main() -> tuple[list[float], list[float]]:
        ages, starts = [], []
        for _ in range(200):
            tick = await clock.next_tick()
            starts.append(ft.t)
            k = (tick.deadline_s - first_arrival) // period
            last_arrival = first_arrival + k * period
            age = tick.deadline_s - last_arrival if k >= 0 else 1.0
            ages.append(age)
            if 0 <= age < 1.5 * period:
                clock.slew(align_step(age, period, margin, 0.1, 0.01 * period))
        return ages, starts

    ages, starts = asyncio.run(main())
    assert ages[-1] == pytest.approx(margin, abs=1e-4)
    intervals = [b - a for a, b in itertools.pairwise(starts)]
    assert all(abs(dt - period) <= 0.01 * period + 1e-3 for dt in intervals)


def test_vehicle_clock_runs_a_due_tick_inside_on_frame() -> None:
    """With on_due set, the frame's tick runs in on_frame itself, before it returns."""
    clock = VehicleClock(0.05, 1.0)
    ran: list[int | None] = []
    clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
    clock.on_frame(500, 0.0)
    assert ran == [500]
    clock.on_frame(520, 0.0)  # early: not due, no tick
    clock.on_frame(550, 0.0)
    assert ran == [500, 550]
    assert clock.stats["ticks"] == 2 and clock.stats["frames_early"] == 1


def test_vehicle_clock_times_out_from_the_last_immediate_tick() -> None:
    """Immediate ticks keep the timeout away; it fires timeout_s after the last of them."""

    async def main() -> None:
        clock = VehicleClock(0.05, 0.2)
        clock.on_due = lambda tick: True
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for k in range(1, 6):  # a frame every 0.1 s for 0.5 s: longer than the timeout
            loop.call_later(0.1 * k, clock.on_frame, 500 + 50 * k, 0.0)
        tick = await clock.next_tick()
        waited = loop.time() - t0
        assert tick.timed_out and clock.stats["ticks"] == 5
        assert waited >= 0.5 + 0.2 - 0.02, waited

    asyncio.run(main())


def test_vehicle_clock_hands_a_refused_or_failed_tick_to_next_tick() -> None:
    async def main() -> None:
        clock = VehicleClock(0.05, 1.0)
        clock.on_due = lambda tick: False  # refused: next_tick hands out the same tick
        clock.on_frame(500, 0.0)
        tick = await clock.next_tick()
        assert tick.vehicle_ms == 500 and tick.index == 0 and clock.stats["ticks"] == 1

        def boom(tick: object) -> bool:
            raise RuntimeError("tick failed")

        clock.on_due = boom
        clock.on_frame(550, 0.0)  # the failure must not vanish in the datagram callback
        with pytest.raises(RuntimeError, match="tick failed"):
            await clock.next_tick()

    asyncio.run(main())


def test_the_first_frames_tick_waits_for_the_start_gate_then_ticks_run_in_on_frame() -> None:
    """The start-up gate holds the first frame's tick (the vehicle waits for its command)
    until the gate is set; the next frames tick inside on_frame again."""

    async def main() -> None:
        clock = VehicleClock(0.05, 1.0)
        ran: list[int | None] = []
        clock.on_due = lambda tick: ran.append(tick.vehicle_ms) is None
        gate = clock.start_gate = asyncio.Event()
        clock.on_frame(0, 0.0)
        assert ran == []  # not run in the callback: the gate is not set
        waiting = asyncio.create_task(clock.next_tick())
        await asyncio.sleep(0.05)
        assert not waiting.done()  # held while the start-up is not done
        gate.set()
        tick = await waiting
        assert tick.vehicle_ms == 0 and tick.index == 0
        clock.on_frame(50, 0.0)
        assert ran == [50] and clock.stats["ticks"] == 2
        assert clock.stats["start_gate_timeouts"] == 0

    asyncio.run(main())


def test_a_start_gate_never_set_holds_the_first_tick_half_the_timeout_and_is_counted() -> None:
    async def main() -> None:
        clock = VehicleClock(0.05, 0.2)
        clock.start_gate = asyncio.Event()  # never set
        loop = asyncio.get_running_loop()
        clock.on_frame(0, 0.0)
        t0 = loop.time()
        tick = await clock.next_tick()
        assert tick.vehicle_ms == 0 and not tick.timed_out
        assert loop.time() - t0 >= 0.1 - 0.01
        assert clock.stats["start_gate_timeouts"] == 1 and clock.start_gate is None

    asyncio.run(main())
