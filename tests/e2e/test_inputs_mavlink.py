"""Values from outside the service over MAVLink: ``autopilot run`` against ``auv-sitl
--lockstep`` whose flight controller lies (scenario events ``fc_param`` and
``speed_reading``), or a GCS on a router. Each test asserts what the vehicle did (the SITL's
ground truth), the mode in the flight record and the STATUSTEXT on the wire (the service's
tlog). Figures in docs/inputs.md.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from auv_common.record import read
from tests.support.sitl_harness import write_config

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(240)]

LIE_S = 15.0  # the lie arrives mid-dive, as in the findings (the paper dive at 15 s)
TARGET_M = 10.0
SERVICE = {"target_depth_m": TARGET_M, "telemetry": {"speed_source": "vfr_hud"}}


def _scenario(tmp: Path, name: str, events: list[dict[str, Any]], duration_s: float) -> Path:
    """The paper dive (surface to 10 m at 1.5 m/s, +2 N, 0.1 m/s current, noise) plus events."""
    body = {
        "name": name,
        "duration_s": duration_s,
        "noise": True,
        "initial": {"depth_m": 0.0, "pitch_deg": 0.0, "speed_mps": 1.5},
        "events": [
            {"time_s": 0.0, "kind": "depth_target", "depth_m": TARGET_M},
            {"time_s": 0.0, "kind": "buoyancy", "net_buoyancy_n": 2.0},
            {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
            *events,
        ],
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def _texts(tlog: Path) -> list[str]:
    """Every STATUSTEXT the service sent, chunks (same id) joined."""
    out: list[str] = []
    last_id = None
    mlog = mavutil.mavlink_connection(str(tlog))
    while (m := mlog.recv_match(type="STATUSTEXT")) is not None:
        if m.get_srcComponent() != 191:
            continue
        if m.id and m.id == last_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        last_id = m.id or None
    return out


def _fly(
    loop: Any, tools: Any, name: str, events: list[dict[str, Any]], duration_s: float = 40.0,
    config: dict[str, Any] | None = None, sitl_args: tuple[str, ...] = (),
) -> dict[str, Any]:  # fmt: skip
    truth = loop.tmp / f"{name}-truth.jsonl"
    tlog = loop.tmp / f"{name}.tlog"
    loop.record = loop.tmp / f"{name}.jsonl"
    cfg = {**SERVICE, **(config or {}), "record": {"tlog": str(tlog)}}
    scen = _scenario(loop.tmp, name, events, duration_s)
    sitl = loop.sitl(scen, *sitl_args, truth=truth, name=name)
    svc = loop.service(config=cfg, name=f"svc-{name}")
    sitl.wait(180)
    time.sleep(0.2)
    svc.signal(15)
    code = svc.wait(10)
    log = svc.output()
    assert code == 0, log[-3000:]
    assert "Traceback" not in log, log[-3000:]
    rows = loop.rows()
    true = read(truth)
    return {"rows": rows, "truth": true, "texts": _texts(tlog), "log": log}


def _true_depth(run: dict[str, Any], after_s: float) -> np.ndarray:
    return np.array([r["depth_m"] for r in run["truth"] if r["t_s"] >= after_s])


def _summary(run: dict[str, Any]) -> str:
    z = _true_depth(run, 0.0)
    return f"true depth max {z.max():.2f} end {z[-1]:.2f}; texts {run['texts'][-12:]}"


@pytest.mark.parametrize(
    ("name", "value", "text"),
    [
        ("BARO_SPEC_GRAV", "2", "BARO_SPEC_GRAV 2 refused: outside [0.9, 1.1]"),
        ("BARO_SPEC_GRAV", "1e9", "BARO_SPEC_GRAV 1e+09 refused: outside [0.9, 1.1]"),
        ("BARO2_GND_PRESS", "1", "BARO2_GND_PRESS 1 refused: outside [80000, 120000] Pa"),
    ],
)
def test_an_implausible_depth_reference_in_flight_is_refused_and_the_dive_goes_on(
    loop: Any, tools: Any, name: str, value: str, text: str
) -> None:
    ev = {"time_s": LIE_S, "kind": "fc_param", "name": name, "value": value}
    run = _fly(loop, tools, f"ref-{name}-{value}", [ev])
    assert text in run["texts"], _summary(run)
    refs = [t for t in run["texts"] if t.startswith("Depth ref")]
    assert refs == ["Depth ref 102000 Pa SG 1.000 (BARO2_GND_PRESS, BARO_SPEC_GRAV)"], refs
    after = [r for r in run["rows"] if r["t_s"] >= LIE_S]
    assert all(r["mode"] == "control" for r in after), {r["mode"] for r in after}
    assert any(text in r["input_event"] for r in after)
    z = _true_depth(run, LIE_S)
    # taken as they came, SG 2 would take the vehicle to 20 m, 1e9 to 37 m, 1 Pa to the
    # surface
    assert abs(z[-1] - TARGET_M) < 0.2 and z.max() < TARGET_M + 0.5, _summary(run)


def test_a_plausible_but_large_reference_change_in_flight_is_held_until_the_surface(
    loop: Any, tools: Any
) -> None:
    """Without VFR_HUD (no speed source, not sent) there is nothing to cross-check it with."""
    ev = {"time_s": LIE_S, "kind": "fc_param", "name": "BARO2_GND_PRESS", "value": "90000"}
    vehicle = write_config(loop.tmp / "no-vfr-hud.yaml", {"rates": {"vfr_hud_hz": 0.0}})
    run = _fly(loop, tools, "ref-held", [ev], config={"telemetry": {"speed_source": "config"}},
               sitl_args=("--config", str(vehicle)))  # fmt: skip
    held = [t for t in run["texts"] if "held until surface" in t]
    assert held == ["Depth ref 90000 Pa SG 1.000 held until surface: moves depth 1.22 m > 0.5 m"]
    rows = [r for r in run["rows"] if r["t_s"] >= LIE_S]
    assert any(r["input_event"].startswith("depth_ref_held") for r in rows)
    assert all(r["mode"] == "control" for r in rows)
    z = _true_depth(run, LIE_S)
    # applied silently, it would hold 8.78 m for a 10 m target
    assert abs(z[-1] - TARGET_M) < 0.2 and z.min() > TARGET_M - 0.5, _summary(run)


def test_a_reference_change_the_flight_controllers_own_depth_disagrees_with_is_refused(
    loop: Any, tools: Any
) -> None:
    """With VFR_HUD (the speed source) the flight controller's own depth is a second
    source: a new reference that moves the decoded depth away from it is refused."""
    ev = {"time_s": LIE_S, "kind": "fc_param", "name": "BARO2_GND_PRESS", "value": "90000"}
    run = _fly(loop, tools, "ref-cross", [ev])
    said = [t for t in run["texts"] if t.startswith("Depth ref 90000 Pa SG 1.000 refused")]
    assert len(said) == 1 and "m, the flight controller's own " in said[0], run["texts"]
    rows = [r for r in run["rows"] if r["t_s"] >= LIE_S]
    assert all(r["mode"] == "control" for r in rows)
    z = _true_depth(run, LIE_S)
    assert abs(z[-1] - TARGET_M) < 0.2 and z.min() > TARGET_M - 0.5, _summary(run)


@pytest.mark.parametrize(("values", "label"), [([0.0], "zero"), ([0.0, 5.0], "alternating")])
def test_a_speed_the_vehicle_cannot_have_is_not_flown(
    loop: Any, tools: Any, values: list[float], label: str
) -> None:
    ev = {"time_s": LIE_S, "kind": "speed_reading", "values_mps": values}
    run = _fly(loop, tools, f"speed-{label}", [ev])
    lost = [t for t in run["texts"] if t.startswith("Speed source lost")]
    assert lost and lost[0].endswith("configured 1.50 m/s"), run["texts"]
    rows = [r for r in run["rows"] if r["t_s"] >= LIE_S + 0.2]
    assert all(r["speed_mps"] == 1.5 and r["mode"] == "control" for r in rows)
    assert any(r["input_event"].startswith("speed_fallback") for r in run["rows"])
    # true depth error over the last 15 s (the readings taken as they came: RMS 0.81 m at
    # 0 m/s, 0.29 m alternating, with the fin swinging between its limits)
    z = _true_depth(run, 25.0)
    rms = float(np.sqrt(np.mean((z - TARGET_M) ** 2)))
    cmd = np.array([r["elevator_cmd_rad"] for r in rows])
    travel = float(np.degrees(np.abs(np.diff(cmd)).sum()))
    print(f"\n{label}: true depth RMS {rms:.4f} m, fin travel after the lie {travel:.0f} deg")
    assert rms < 0.05, _summary(run)
    assert travel < 1500.0  # the honest flight's ~1,000 deg, not 18,600


def test_a_live_parameter_that_would_overshoot_is_refused_over_mavlink(
    loop: Any, tools: Any, hub_factory: Any
) -> None:
    """GOV_PIT_RATE_MAX 0.01 (its declared minimum) from a GCS on a router: refused with
    the reason (the braking rate); GOV_PIT_ACC_MAX 0.01 is refused below its minimum, 0.05
    (the minimum) is accepted and flown without overshoot."""
    from autopilot.link import mavlink

    hub = hub_factory(loop.sitl_port)
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{hub.port}", source_system=255, source_component=190
    )
    tlog = loop.tmp / "params.tlog"
    truth = loop.tmp / "params-truth.jsonl"
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        svc = loop.service(port=hub.port, config={**SERVICE, "record": {"tlog": str(tlog)}})

        def value(name: bytes, v: float) -> float:
            gcs.mav.param_set_send(1, 191, name, v, mavlink.MAV_PARAM_TYPE_REAL32)
            end = time.monotonic() + 15.0
            while time.monotonic() < end:
                m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                if m is not None and m.param_id == name.decode():
                    return float(m.param_value)
            raise AssertionError(f"no PARAM_VALUE {name!r}:\n{svc.output()[-2000:]}")

        end = time.monotonic() + 15.0  # the router learns the service from its heartbeat
        while time.monotonic() < end:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcComponent() == 191:
                break
        assert value(b"GOV_PIT_RATE_MAX", 0.01) == pytest.approx(0.3)  # refused: unchanged
        assert value(b"GOV_PIT_ACC_MAX", 0.01) == pytest.approx(0.35)  # refused: unchanged
        assert value(b"GOV_PIT_ACC_MAX", 0.05) == pytest.approx(0.05)  # accepted
        sitl = loop.sitl(_scenario(loop.tmp, "params", [], 90.0), truth=truth)
        assert tools.finish(sitl, svc, 200) == 0
    finally:
        gcs.close()
    texts = _texts(tlog)
    assert any(
        t.startswith("GOV_PIT_RATE_MAX: ") and "below the braking pitch rate 0.1" in t
        for t in texts
    ), texts
    assert "GOV_PIT_ACC_MAX: 0.01 is below the minimum 0.05" in texts, texts
    z = np.array([r["depth_m"] for r in read(truth)])
    rows = loop.rows()
    assert all(r["mode"] == "control" for r in rows[40:])
    # GOV_PIT_ACC_MAX 0.01 (below the declared floor 0.05, refused) would give a growing
    # oscillation (12.6 -> 7.5 -> 15.0 m); 0.05 without a braking curve that knows of it,
    # 10.58 m
    assert z.max() < TARGET_M + 0.5 and abs(z[-1] - TARGET_M) < 0.2, (z.max(), z[-1])
