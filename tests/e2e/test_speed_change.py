"""Speed changes in flight (issue 13.2): the controller takes its forward speed from
telemetry (VFR_HUD.groundspeed, ``telemetry.speed_source: vfr_hud``) and the adaptive
SMC stays in spec through config/scenarios/speed-change.yaml over MAVLink in lockstep.

The campaign's fair spec (auv_lab/spec.py) is written for one step at one speed followed
by disturbance events; here the speed changes in the middle of each depth change, so the
same rule is applied to each step with the bound taken over the speeds it sees: the
pitch-limited time ``T`` to cover ``|dz|`` at ``u(t) sin(theta_max)`` (``u`` stepping when
the scenario sets a new speed). Each step must settle (within 5 % of the step) in at
most 1.35 x T, overshoot at most 0.2 m, and hold a steady RMS of at most 0.05 m over the
last 3 s before the next step.
"""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from autopilot.control.config import ControlConfig
from auv_common.processes import children, free_udp_port, service_argv, sitl_argv, start, udpout
from auv_common.record import read
from auv_lab.metrics import compute_metrics
from auv_lab.spec import Spec
from sitl.scenario import load_scenario

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "config" / "scenarios" / "speed-change.yaml"


def _steps(path: Path) -> list[tuple[float, float, float, list[tuple[float, float]]]]:
    """(time, from depth, to depth, speed profile) of each depth change after the first;
    the profile is every (time, surge speed) in force from the step on."""
    sc = load_scenario(path)
    speeds = [(0.0, sc.initial.speed_mps)]
    speeds += [(e.time_s, e.params["speed_mps"]) for e in sc.events if e.kind == "set_speed"]
    depth, out = sc.initial.depth_m, []
    for ev in sc.events:
        if ev.kind == "depth_target" and ev.params["depth_m"] != depth:
            t = ev.time_s
            now = max((s for s in speeds if s[0] <= t), key=lambda s: s[0])[1]
            profile = [(t, now), *[s for s in speeds if s[0] > t]]
            out.append((t, depth, ev.params["depth_m"], profile))
            depth = ev.params["depth_m"]
    return out


def pitch_limited_s(dz_m: float, profile: list[tuple[float, float]], theta_max: float) -> float:
    """Time to cover ``|dz|`` at ``u sin(theta_max)``, ``u`` following ``profile``."""
    left, t0 = abs(dz_m), profile[0][0]
    for (t, u), nxt in zip(profile, [*profile[1:], (math.inf, 0.0)], strict=True):
        rate = u * math.sin(theta_max)
        if left <= rate * (nxt[0] - t):
            return t + left / rate - t0
        left -= rate * (nxt[0] - t)
    return math.inf


def _columns(rows: list[dict[str, Any]], t0: float, t1: float) -> dict[str, np.ndarray]:
    sel = [r for r in rows if t0 <= r["t_s"] < t1]
    keys = ("t_s", "depth_m", "target_depth_m", "elevator_cmd_rad", "pitch_rad", "pred_error")
    return {k: np.array([float(r[k]) for r in sel]) for k in keys}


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


def _judge(rows: list[dict], steps: list, end_s: float) -> list[dict[str, Any]]:
    spec, theta_max = Spec(), ControlConfig().governor.theta_max_rad
    out = []
    for i, (t, z0, z1, profile) in enumerate(steps):
        t_next = steps[i + 1][0] if i + 1 < len(steps) else end_s
        m = compute_metrics(_columns(rows, t, t_next), steady_window_s=spec.steady_window_s)
        bound = pitch_limited_s(z1 - z0, profile, theta_max)
        speeds = "->".join(f"{u:.1f}" for tt, u in profile if tt < t + bound)
        out.append({"t": t, "speeds": speeds, "dz": z1 - z0, "settle": m.settling_time_s,
                    "bound": bound, "limit": spec.settle_factor * bound,
                    "overshoot": m.overshoot_m, "steady_rms": m.steady_rms_final_m})  # fmt: skip
    return out


def _table(res: list[dict[str, Any]]) -> str:
    return "\n".join(
        f"  step at {r['t']:.0f} s, dz {r['dz']:+.0f} m at {r['speeds']} m/s: settle "
        f"{r['settle']:.2f} s = {r['settle'] / r['bound']:.2f} x bound {r['bound']:.2f} s "
        f"(limit 1.35), overshoot {r['overshoot']:.3f} m, steady RMS {r['steady_rms']:.4f} m"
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
    res = _judge(rows, _steps(SCENARIO), load_scenario(SCENARIO).duration_s)
    print("asmc, speed from VFR_HUD:\n" + _table(res))
    assert [r["speeds"] for r in res] == ["1.5->1.0", "1.0->2.0", "2.0"]
    for r in res:
        assert r["settle"] <= r["limit"], _table(res)
        assert r["overshoot"] <= Spec().overshoot_max_m, _table(res)


def test_asmc_steady_rms_in_spec_before_each_next_step(vfr_flight) -> None:
    rows, _, _ = vfr_flight
    res = _judge(rows, _steps(SCENARIO), load_scenario(SCENARIO).duration_s)
    assert all(r["steady_rms"] <= Spec().steady_rms_max_m for r in res), _table(res)


def test_without_a_speed_source_it_says_so_once_and_flies_the_configured_speed(
    tmp_path: Path,
) -> None:
    rows, _, out = _fly(tmp_path, "config")
    assert out.count("no speed source: the configured speed is used") == 1, out[-2000:]
    assert {r["speed_mps"] for r in rows if r["mode"] == "control"} == {1.5}
    res = _judge(rows, _steps(SCENARIO), load_scenario(SCENARIO).duration_s)
    print("asmc, configured speed 1.5 m/s (no speed source):\n" + _table(res))
    # the comparison the speed source is for: at 2.0 m/s the fixed speed settles slower
    assert res[2]["settle"] > Spec().settle_factor * res[2]["bound"], _table(res)
