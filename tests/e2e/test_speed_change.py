"""Speed changes in flight: the controller takes its forward speed from
telemetry (VFR_HUD.groundspeed, ``telemetry.speed_source: vfr_hud``) and the adaptive
SMC stays in spec through config/scenarios/speed-change.yaml over MAVLink in lockstep.

Judged as ``auv-experiment`` judges the scenario (``judge: steps``, auv_lab.judge): the
speed changes in the middle of each depth change, so each step's bound is taken over the
speeds it sees: the pitch-limited time ``T`` to cover ``|dz|`` at ``u(t) sin(theta_max)``
(``u`` stepping when the scenario sets a new speed). Each step must settle (within 5 % of
the step) in at most 1.35 x T, overshoot at most 0.2 m, and hold a steady RMS of at most
0.05 m over the last 3 s before the next step.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from autopilot.control.config import ControlConfig
from auv_common.record import read
from auv_lab import judge
from auv_lab.processes import children, free_udp_port, service_argv, sitl_argv, start, udpout
from auv_lab.spec import Spec
from sitl.scenario import load_scenario
from sitl.vehicle_config import load_vehicle

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(180)]

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "config" / "scenarios" / "speed-change.yaml"
PLANT = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml").plant


def _fly(tmp: Path, source: str) -> tuple[list[dict], list[dict], str]:
    """auv-sitl in lockstep on the scenario and ``autopilot run`` with ``speed_source``:
    the service's record, the SITL's truth and the service's output."""
    truth, record = tmp / "truth.jsonl", tmp / "flight.jsonl"
    cfg = tmp / "autopilot.yaml"
    cfg.write_text(yaml.safe_dump(
        {"telemetry": {"speed_source": source}, "control": {"controller": "asmc"}}
    ))  # fmt: skip
    port = free_udp_port()
    with children(tmp / "logs") as started:
        sitl = start(started, "sitl", sitl_argv(port, SCENARIO, lockstep=True, truth=truth), tmp)
        svc = start(started, "autopilot", service_argv(cfg, udpout(port), record_path=record), tmp)
        sitl.wait(150)
        svc.signal(signal.SIGTERM)
        assert svc.wait(10) == 0, svc.output()[-3000:]
        out = svc.output()
    true_rows = [json.loads(x) for x in truth.read_text().splitlines()]
    return read(record), [r for r in true_rows if "t_s" in r], out


@pytest.fixture(scope="module")
def vfr_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[list, list, str]:
    return _fly(tmp_path_factory.mktemp("speed-vfr"), "vfr_hud")


def _judge(rows: list[dict]) -> list[dict[str, Any]]:
    """Each step of the scenario judged as ``auv-experiment`` judges it (auv_lab.judge)."""
    plan = judge.plan(load_scenario(SCENARIO), PLANT, ControlConfig().governor.theta_max_rad)
    keys = ("t_s", "depth_m", "target_depth_m", "elevator_cmd_rad", "pitch_rad", "pred_error")
    columns = {k: np.array([float(r[k]) for r in rows]) for k in keys}
    verdict = judge.evaluate(plan, columns)
    return [
        {"title": sec.title, "speeds": sec.detail.split(" m/s")[0], "settle": m["settling_time_s"],
         "limit": sec.criteria[0].limit, "overshoot": m["overshoot_m"],
         "steady_rms": m["steady_rms_final_m"], "pass": ok}
        for sec, m, ok in zip(plan.sections, verdict.metrics, verdict.passes, strict=True)
    ]  # fmt: skip


def _table(res: list[dict[str, Any]]) -> str:
    return "\n".join(
        f"  {r['title']} at {r['speeds']} m/s: settle {r['settle']:.2f} s (limit "
        f"{r['limit']:.2f} s), overshoot {r['overshoot']:.3f} m, steady RMS "
        f"{r['steady_rms']:.4f} m"
        for r in res
    )


def test_the_controller_gets_the_sitls_surge_speed_from_vfr_hud(vfr_flight) -> None:
    rows, truth, out = vfr_flight
    assert "No speed source" not in out and "no speed source" not in out
    t_truth = np.array([r["t_s"] for r in truth])
    surge = np.array([r["surge_mps"] for r in truth])
    controlled = [r for r in rows if r["mode"] == "control"]
    assert len(controlled) >= len(rows) - 10
    steady = [r for r in controlled if all(abs(r["t_s"] - e) > 0.2 for e in (6.0, 40.0))]
    idx = np.minimum(np.searchsorted(t_truth, [r["t_s"] for r in steady]), len(surge) - 1)
    err = np.abs(np.array([r["speed_mps"] for r in steady]) - surge[idx])
    assert err.max() < 0.02, err.max()
    assert {round(r["speed_mps"], 1) for r in controlled} >= {1.0, 1.5, 2.0}


def test_asmc_settles_in_time_without_overshoot_through_speed_changes(vfr_flight) -> None:
    rows, _, _ = vfr_flight
    res = _judge(rows)
    print("asmc, speed from VFR_HUD:\n" + _table(res))
    assert [r["speeds"] for r in res] == ["1.5 -> 1.0", "1.0 -> 2.0", "2.0"]
    assert [r["limit"] for r in res] == pytest.approx([1.35 * 18.0, 1.35 * 12.0, 1.35 * 10.0])
    for r in res:
        assert r["pass"]["settling"] and r["settle"] <= r["limit"], _table(res)
        assert r["pass"]["overshoot"] and r["overshoot"] <= Spec().overshoot_max_m, _table(res)


def test_asmc_steady_rms_in_spec_before_each_next_step(vfr_flight) -> None:
    rows, _, _ = vfr_flight
    res = _judge(rows)
    assert all(r["steady_rms"] <= Spec().steady_rms_max_m for r in res), _table(res)
    assert all(all(r["pass"].values()) for r in res), _table(res)  # the whole judgement


def test_without_a_speed_source_it_says_so_once_and_flies_the_configured_speed(
    tmp_path: Path,
) -> None:
    rows, _, out = _fly(tmp_path, "config")
    assert out.count("no speed source: the configured speed is used") == 1, out[-2000:]
    assert {r["speed_mps"] for r in rows if r["mode"] == "control"} == {1.5}
    res = _judge(rows)
    print("asmc, configured speed 1.5 m/s (no speed source):\n" + _table(res))
    # the comparison the speed source is for: at 2.0 m/s the fixed speed settles slower
    assert res[2]["settle"] > res[2]["limit"] and not res[2]["pass"]["settling"], _table(res)
