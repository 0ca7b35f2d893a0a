"""The judgement a scenario declares (auv_lab.judge) on synthetic records: the bound of a
step flown at changing speeds, per-step windows, the hold's band and failsafe times, the
authority monitor's detection, and the vehicle's clock under a real-time record."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from auv_common.settings import ConfigError
from auv_lab import experiment, judge
from auv_lab.spec import Spec
from sitl.scenario import load_scenario, scenario_from_mapping
from sitl.vehicle_config import load_vehicle

PLANT = load_vehicle("config/vehicles/remus100.yaml").plant
THETA_MAX = ControlConfig().governor.theta_max_rad  # 30 deg: u sin(theta_max) = u / 2
SCENARIOS = Path("config/scenarios")
DT = 0.05


def _record(t_end: float, depth, target, **extra) -> dict[str, np.ndarray]:
    t = np.arange(0.0, t_end, DT)
    rec = {
        "t_s": t,
        "depth_m": np.array([depth(x) for x in t], dtype=float),
        "target_depth_m": np.array([target(x) for x in t], dtype=float),
        "elevator_cmd_rad": np.zeros_like(t),
        "pitch_rad": np.zeros_like(t),
    }
    rec.update({k: np.array([f(x) for x in t], dtype=float) for k, f in extra.items()})
    return rec


def _scenario(events: list[dict], **head) -> object:
    data = {"name": "t", "duration_s": 60.0, "initial": {"depth_m": 5.0, "speed_mps": 1.5}}
    data.update(head)
    return scenario_from_mapping({**data, "events": events}, "test.yaml")


def test_each_shipped_scenario_declares_what_it_is_judged_by() -> None:
    kinds = {p.stem: load_scenario(p).judge for p in sorted(SCENARIOS.glob("*.yaml"))}
    assert kinds == {
        "paper": "steps",
        "speed-change": "steps",
        "hold": "hold",
        "dropout": "hold",
        "fin-stuck": "authority",
        "fin-stuck-dive": "authority",
    }
    for path in SCENARIOS.glob("*.yaml"):  # auto would choose the same
        sc = load_scenario(path)
        auto = judge.resolve(type(sc)(**{**sc.__dict__, "judge": "auto"}))
        assert auto == sc.judge, path


def test_an_unknown_judgement_is_an_error_naming_the_choices() -> None:
    with pytest.raises(ConfigError) as err:
        _scenario([], judge="vibes")
    assert str(err.value.problems[0]) == (
        "test.yaml: judge: 'vibes' is not one of auto, steps, hold, authority, none"
    )


def test_a_judgement_the_events_do_not_fit_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "flat.yaml"
    path.write_text(
        "judge: steps\nduration_s: 10\ninitial: {depth_m: 5}\n"
        "events:\n  - {time_s: 0, kind: depth_target, depth_m: 5}\n",
        encoding="utf-8",
    )
    assert experiment.main([str(path), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == (
        f"error: {path}: judge: scenario '' has no depth change: nothing to judge as steps\n"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("kind", "words"),
    [("hold", "no depth_target: nothing to judge as a hold"),
     ("authority", "no fin fault: nothing to judge as authority")],
)  # fmt: skip
def test_hold_without_a_target_and_authority_without_a_fault_are_refused(
    kind: str, words: str
) -> None:
    with pytest.raises(ValueError, match=words):
        judge.plan(_scenario([], judge=kind), PLANT, THETA_MAX)


def test_the_step_bound_follows_the_speeds_each_step_sees() -> None:
    """speed-change.yaml: 10 m at 1.5 m/s for 4 s (3 m) then 1.0 m/s (7 m in 14 s): 18 s;
    back up at 1.0 m/s for 4 s (2 m), then 2.0 m/s (8 m in 8 s): 12 s; 10 m at 2.0: 10 s."""
    p = judge.plan(load_scenario(SCENARIOS / "speed-change.yaml"), PLANT, THETA_MAX)
    assert p.kind == "steps" and len(p.sections) == 3
    limits = [s.criteria[0].limit for s in p.sections]
    assert limits == pytest.approx([1.35 * 18.0, 1.35 * 12.0, 1.35 * 10.0])
    assert [s.title for s in p.sections] == [
        "step 1: 5 -> 15 m at 2 s",
        "step 2: 15 -> 5 m at 36 s",
        "step 3: 5 -> 15 m at 62 s",
    ]
    assert p.sections[0].detail.startswith("1.5 -> 1.0 m/s: T = 18 s")
    # the paper: one speed, the 0.1 m/s current along the dive: 10 / (0.75 + 0.1)
    paper = judge.plan(load_scenario(SCENARIOS / "paper.yaml"), PLANT, THETA_MAX)
    assert paper.sections[0].criteria[0].limit == pytest.approx(1.35 * 10.0 / 0.85)
    assert [c.name for c in paper.sections[0].criteria] == [
        "settling", "overshoot", "steady_before", "recovery", "steady_final",
    ]  # fmt: skip


def test_each_shipped_step_is_within_the_plants_reach_at_the_pitch_limit() -> None:
    """The pitch-limited way in (auv_lab.spec.pitch_limited_settling_s flown from each step)
    takes longer than the pure dive T (it pitches over first) and less than the limit: a
    controller that misses a limit here is not failed by the clock."""
    for name in ("paper", "speed-change"):
        sc = load_scenario(SCENARIOS / f"{name}.yaml")
        p = judge.plan(sc, PLANT, THETA_MAX)
        steps = judge.depth_steps(sc)
        for i, (step, section) in enumerate(zip(steps, p.sections, strict=True)):
            end = steps[i + 1].time_s if i + 1 < len(steps) else sc.duration_s
            reach = judge.attainable_s(sc, step, end, PLANT, THETA_MAX, Spec(), 1.5)
            limit = section.criteria[0].limit
            assert limit / 1.35 < reach < limit, (name, section.title, reach, limit)
            assert f"(pitch-limited way in: {reach:.3g} s)" in section.detail


def test_a_current_against_the_step_that_stops_it_gives_an_infinite_bound() -> None:
    sc = _scenario([
        {"time_s": 0, "kind": "depth_target", "depth_m": 0.0},
        {"time_s": 0, "kind": "current", "vertical_mps": 1.0, "horizontal_mps": 0.0},
    ])  # fmt: skip
    step = judge.depth_steps(sc)[0]
    assert math.isinf(judge.pitch_limited_bound_s(sc, step, THETA_MAX, 1.5))


def _two_steps(settle_2_s: float) -> dict[str, np.ndarray]:
    """5 -> 15 m at 2 s (within 5 % at 20 s), 15 -> 5 m at 36 s (within 5 % after
    ``settle_2_s``); the target reaches the record one tick after each step."""

    def depth(t: float) -> float:
        if t < 36.0:
            return 5.0 + 10.0 * min(1.0, max(0.0, (t - 2.0) / 18.0))
        return 15.0 - 10.0 * min(1.0, (t - 36.0) / settle_2_s)

    def target(t: float) -> float:
        return 5.0 if t < 2.0 + DT else 15.0 if t < 36.0 + DT else 5.0

    return _record(62.0, depth, target)


def test_each_step_is_measured_in_its_own_window_and_judged_on_its_own_limit() -> None:
    sc = _scenario([
        {"time_s": 0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 2, "kind": "depth_target", "depth_m": 15.0},
        {"time_s": 6, "kind": "set_speed", "speed_mps": 1.0},
        {"time_s": 36, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 40, "kind": "set_speed", "speed_mps": 2.0},
    ], duration_s=62.0)  # fmt: skip
    p = judge.plan(sc, PLANT, THETA_MAX)  # limits 24.3 s and 16.2 s
    good = judge.evaluate(p, _two_steps(12.0))
    m1, m2 = good.metrics
    assert m1["step_time_s"] == pytest.approx(2.05)
    assert m1["step_size_m"] == pytest.approx(10.0, abs=0.03)  # from the depth at that tick
    # within 0.5 m of 15 from 2 + 17.1 s on, measured from the tick the target arrived
    assert m1["settling_time_s"] == pytest.approx(17.1 - 0.05, abs=0.06)
    assert m2["step_size_m"] == pytest.approx(-10.0, abs=0.05)
    assert m2["settling_time_s"] == pytest.approx(12.0 * 0.95 - 0.05, abs=0.06)
    assert good.passes[0] == {"settling": True, "overshoot": True, "steady_final": True}
    assert good.meets is True
    late = judge.evaluate(p, _two_steps(18.0))  # 17.1 s > 16.2 s: only step 2 fails
    assert late.passes[0]["settling"] and not late.passes[1]["settling"]
    assert late.meets is False


def _hold_record(entry_s: float, exit_s: float, peak_m: float) -> dict[str, np.ndarray]:
    """Hold 5 m; depth data lost 15-17 s (NaN), failsafe from 15 + entry_s to 17 + exit_s,
    a bump of ``peak_m`` after the data return, gone by 20 s."""

    def depth(t: float) -> float:
        if 15.0 <= t < 17.0:
            return math.nan
        bump = peak_m * math.sin(math.pi * (t - 17.0) / 3.0) if 17.0 <= t < 20.0 else 0.0
        return 5.0 + bump

    def failsafe(t: float) -> float:
        return 1.0 if 15.0 + entry_s <= t < 17.0 + exit_s else 0.0

    return _record(30.0, depth, lambda t: 5.0, failsafe=failsafe)


def test_hold_judges_the_band_the_failsafe_entry_and_exit_and_the_recovery() -> None:
    p = judge.plan(load_scenario(SCENARIOS / "dropout.yaml"), PLANT, THETA_MAX)
    crit = {c.name: c.limit for c in p.sections[0].criteria}
    assert crit == pytest.approx({
        "hold_band": 0.1, "hold_rms": 0.05, "failsafe_entry": 0.6, "failsafe_exit": 0.2,
        "recovery": 8.0,
    })  # fmt: skip
    v = judge.evaluate(p, _hold_record(0.5, 0.1, 0.3))
    m = v.metrics[0]
    assert m["failsafe_entry_s"] == pytest.approx(0.5)
    assert m["failsafe_exit_s"] == pytest.approx(0.1)
    # the 0.3 m bump is back within 0.1 m at 17 + 3 (1 - asin(1/3)/pi) = 19.68 s
    assert m["recovery_time_s"] == pytest.approx(3.0 - 3.0 * math.asin(1 / 3) / math.pi, abs=0.06)
    assert m["hold_error_max_m"] == pytest.approx(0.0)  # the bump is inside the allowance
    assert v.meets is True
    slow = judge.evaluate(p, _hold_record(0.9, 0.5, 0.3)).passes[0]
    assert not slow["failsafe_entry"] and not slow["failsafe_exit"] and slow["recovery"]


def test_hold_fails_a_depth_outside_the_band_away_from_any_upset() -> None:
    p = judge.plan(load_scenario(SCENARIOS / "hold.yaml"), PLANT, THETA_MAX)
    assert [c.name for c in p.sections[0].criteria] == ["hold_band", "hold_rms"]
    drift = _record(30.0, lambda t: 5.0 + (0.15 if 10.0 < t < 11.0 else 0.0), lambda t: 5.0)
    v = judge.evaluate(p, drift)
    assert v.metrics[0]["hold_error_max_m"] == pytest.approx(0.15)
    assert v.passes[0] == {"hold_band": False, "hold_rms": True}


def _health(first_lost_s: float, alarm_at: float | None = None):
    def f(t: float) -> float:
        if alarm_at is not None and alarm_at <= t < alarm_at + 0.2:
            return 1.0
        return 2.0 if t >= first_lost_s else 0.0

    return f


def test_authority_judges_the_verdict_and_its_detection_time_after_the_fault() -> None:
    p = judge.plan(load_scenario(SCENARIOS / "fin-stuck.yaml"), PLANT, THETA_MAX)
    assert p.kind == "authority" and p.sections[0].title == "fin_stuck at 15 s"
    assert p.sections[0].deadlines == (
        judge.Deadline(18.0, "detection limit (3 s)", panel="authority"),
    )  # drawn on the authority panel

    def rec(health):
        return _record(30.0, lambda t: 5.0, lambda t: 5.0, authority_health=health,
                       authority_effectiveness=lambda t: 1.0)  # fmt: skip

    v = judge.evaluate(p, rec(_health(16.2)))
    m = v.metrics[0]
    assert m["authority_verdict"] == "lost" and m["detection_time_s"] == pytest.approx(1.2)
    assert v.meets is True
    late = judge.evaluate(p, rec(_health(18.5))).passes[0]
    assert late == {"no_false_alarm": True, "detection": False}
    false_alarm = judge.evaluate(p, rec(_health(16.2, alarm_at=5.0)))
    assert false_alarm.metrics[0]["alarms_before_fault"] == 4.0  # 0.2 s at 20 Hz
    assert false_alarm.passes[0]["no_false_alarm"] is False
    never = judge.evaluate(p, rec(lambda t: 0.0))
    assert never.metrics[0]["authority_verdict"] == "ok" and not never.meets


def test_a_controller_without_a_monitor_is_not_judged_on_authority() -> None:
    p = judge.plan(load_scenario(SCENARIOS / "fin-stuck.yaml"), PLANT, THETA_MAX)
    pid = _record(30.0, lambda t: 5.0, lambda t: 5.0, authority_health=lambda t: 0.0,
                  authority_effectiveness=lambda t: math.nan)  # fmt: skip
    v = judge.evaluate(p, pid)
    assert v.passes == (None,) and v.meets is None


def test_a_real_time_record_is_put_on_the_vehicles_clock() -> None:
    """The service started 3.2 s after the SITL: its tick clock reads 3.2 s less than the
    vehicle's (ticks carry the newest time_boot_ms, up to one telemetry period old)."""
    t = np.arange(0.0, 40.0, DT)
    vehicle = t + 3.2 - 0.02
    vehicle[:3] = math.nan  # before the first telemetry
    rec = {"t_s": t, "vehicle_time_s": vehicle}
    assert experiment.vehicle_clock_offset_s(rec) == pytest.approx(-3.18)
    assert experiment.vehicle_clock_offset_s({"t_s": t}) == 0.0
    # the clocks jitter: one tick (the 500th) heard vehicle time 28.2 s 40 ms fresher than the
    # shift says; it is placed at that time, not before it
    vehicle[500] += 0.04
    on_vehicle = experiment.on_vehicle_clock(rec)
    assert on_vehicle[500] == pytest.approx(t[500] + 3.18 + 0.04)
    assert on_vehicle[501] == pytest.approx(t[501] + 3.18)
    assert on_vehicle[0] == pytest.approx(3.18)  # before any telemetry: the shift alone
    assert np.all(np.diff(on_vehicle) >= 0.0)


def test_a_late_tick_clock_no_longer_puts_the_displacement_in_the_overshoot_window(
    tmp_path: Path,
) -> None:
    """The paper's step on a wall-clock record whose tick clock runs 0.3 s behind the SITL's:
    read as ticked, the 0.5 m displacement at the vehicle's 25 s falls before the record's
    25 s and counts as overshoot (as a busy machine once showed); load_run reads it on the
    vehicle's clock, where the overshoot is the flight's own."""
    import json

    from auv_common.record import json_line

    lag = 0.3
    flight, truth = tmp_path / "flight.jsonl", tmp_path / "truth.jsonl"
    rows, true_rows = [], []
    for k in range(int(50.0 / DT)):
        tv = k * DT  # vehicle time
        z = 10.0 * min(1.0, tv / 14.0) + 0.04 * math.exp(-max(0.0, tv - 14.0)) * (tv > 14.0)
        z += 0.5 * math.exp(-(tv - 25.0) / 1.5) if tv >= 25.0 else 0.0
        rows.append({"t_s": tv - lag + 0.01, "depth_m": z, "pitch_rad": 0.0,
                     "target_depth_m": 10.0, "elevator_cmd_rad": 0.0, "mode": "control",
                     "vehicle_time_s": tv})  # fmt: skip
        true_rows.append({"t_s": tv, "depth_m": z, "alpha_q": -0.36, "alpha_th": -0.70,
                          "beta": -1.66})  # fmt: skip
    flight.write_text("".join(json_line(r) + "\n" for r in rows), encoding="utf-8")
    truth.write_text("".join(json.dumps(r) + "\n" for r in true_rows), encoding="utf-8")
    run = experiment.load_run(experiment.RunPaths("asmc", tmp_path, flight, truth), (25.0,))
    p = judge.plan(load_scenario(SCENARIOS / "paper.yaml"), PLANT, THETA_MAX)
    on_vehicle = judge.evaluate(p, run.record).metrics[0]
    as_ticked = judge.evaluate(p, {**run.record, "t_s": run.record["service_t_s"]}).metrics[0]
    assert as_ticked["overshoot_m"] > 0.4  # the displacement itself
    assert on_vehicle["overshoot_m"] == pytest.approx(0.04, abs=0.005)
    assert on_vehicle["recovery_time_s"] < 8.0
    assert run.truth_depth_m[500] == pytest.approx(run.record["depth_m"][500])  # truth aligned


def test_judge_none_reports_the_metrics_without_a_verdict() -> None:
    from auv_lab import report

    sc = load_scenario(SCENARIOS / "paper.yaml")
    p = judge.plan(type(sc)(**{**sc.__dict__, "judge": "none"}), PLANT, THETA_MAX)
    assert p.kind == "none" and p.sections[0].criteria == ()
    v = judge.evaluate(p, _two_steps(12.0))
    assert v.passes == (None,) and v.meets is None
    assert math.isfinite(v.metrics[0]["iae_m_s"])
    table = report.metrics_table(p, {"asmc": v})
    assert "meets the spec" not in table and "| iae_m_s |  |" in table


def test_the_table_has_a_heading_row_per_step_and_each_steps_own_limit() -> None:
    from auv_lab import report

    sc = _scenario([
        {"time_s": 0, "kind": "depth_target", "depth_m": 5.0},
        {"time_s": 2, "kind": "depth_target", "depth_m": 15.0},
        {"time_s": 36, "kind": "depth_target", "depth_m": 5.0},
    ], duration_s=62.0)  # fmt: skip
    p = judge.plan(sc, PLANT, THETA_MAX)  # 10 m at 1.5 m/s: T = 13.3 s, limit 18 s
    lines = report.metrics_table(p, {"asmc": judge.evaluate(p, _two_steps(12.0))}).splitlines()
    heads = [ln.split(" | ")[0] for ln in lines if ln.startswith("| **step")]
    assert heads == ["| **step 1: 5 -> 15 m at 2 s**", "| **step 2: 15 -> 5 m at 36 s**"]
    settling = [ln for ln in lines if ln.startswith("| settling_time_s |")]
    assert [ln.split(" | ")[1] for ln in settling] == ["<= 18 s", "<= 18 s"]
    assert all(ln.endswith(" pass |") for ln in settling)
    assert not any(ln.startswith("| recovery_time_s") for ln in lines)  # no upset: no row
    assert lines[-1] == "| **meets the spec** | steps: all criteria | yes |"
