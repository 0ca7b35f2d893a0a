"""The service takes its depth reference from the flight controller.

auv-sitl reports its surface pressure and water density as ArduSub does
(``BARO2_GND_PRESS``, ``BARO_SPEC_GRAV``); here they are far from the standard
atmosphere and fresh water, so a service that ignored them would read the depth
0.44 m off at the surface. The measured depth in the flight record is compared with the SITL's
truth at the surface and at 5 m; the same flight with the standard reference pinned
in the config shows the error the read removes. A reversed servo in the config is
warned about (log and STATUSTEXT), and nothing moves because of it.
"""

from __future__ import annotations

import bisect
import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.support.sitl_harness import write_config

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]

SURFACE_PA = 97000.0  # a deep low plus altitude: 4,325 Pa below the standard atmosphere
SPEC_GRAV = 1.025  # sea water
# what the standard atmosphere and fresh water read at the surface: 0.44 m too shallow
STANDARD_ERROR_M = (SURFACE_PA - 101325.0) / 9800.0

SCENARIO = """\
name: surface-to-5m
description: start at the surface, dive to 5 m and hold, no noise
duration_s: 30.0
noise: false
initial: {depth_m: 0.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""


def _vehicle(tmp: Path) -> Path:
    path = write_config(tmp / "vehicle.yaml")
    data = yaml.safe_load(path.read_text())
    data.setdefault("sensors", {}).update({"surface_pa": SURFACE_PA, "spec_grav": SPEC_GRAV})
    path.write_text(yaml.safe_dump(data))
    return path


def _truth(path: Path) -> tuple[list[float], list[float]]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    rows = [r for r in rows if "t_s" in r]  # the first line describes the run
    return [r["t_s"] for r in rows], [r["depth_m"] for r in rows]


def _errors(rows: list[dict[str, Any]], truth: tuple[list[float], list[float]]) -> dict:
    """Measured minus true depth at the surface (true depth < 0.3 m) and at 5 m
    (true depth within 0.2 m of 5 m), over the rows with a depth."""
    ts, zs = truth
    out: dict[str, list[float]] = {"surface": [], "5m": []}
    for r in rows:
        if not math.isfinite(r["depth_m"]):
            continue
        i = min(bisect.bisect_left(ts, r["t_s"] - 1e-9), len(ts) - 1)
        true = zs[i]
        if true < 0.3:
            out["surface"].append(r["depth_m"] - true)
        elif abs(true - 5.0) < 0.2:
            out["5m"].append(r["depth_m"] - true)
    return out


def _fly(loop: Any, tools: Any, config: dict[str, Any], name: str) -> tuple[dict, str, list]:
    truth = loop.tmp / f"truth-{name}.jsonl"
    loop.record = loop.tmp / f"flight-{name}.jsonl"
    scen = tools.scenario_file(loop.tmp, SCENARIO, f"{name}.yaml")
    sitl = loop.sitl(scen, "--config", str(_vehicle(loop.tmp)), truth=truth, name=f"sitl-{name}")
    svc = loop.service(config=config, name=f"svc-{name}")
    assert tools.finish(sitl, svc, 60) == 0, svc.output()[-3000:]
    rows = loop.rows()
    return _errors(rows, _truth(truth)), svc.output(), rows


@pytest.mark.slow
def test_depth_uses_the_flight_controllers_surface_pressure(loop, tools) -> None:
    got, out, rows = _fly(loop, tools, {"target_depth_m": 5.0}, "fc")
    assert got["surface"] and got["5m"], got
    assert "BARO2_GND_PRESS" in out and "depth reference" in out, out[-3000:]
    worst_surface = max(abs(e) for e in got["surface"])
    worst_5m = max(abs(e) for e in got["5m"])
    assert worst_surface < 0.01, worst_surface
    assert worst_5m < 0.01, worst_5m
    # no depth (failsafe) until the reference was read: a few ticks at most, then control
    first = next(i for i, r in enumerate(rows) if math.isfinite(r["depth_m"]))
    assert first <= 10, first
    assert all(math.isnan(r["depth_m"]) and r["mode"] == "failsafe" for r in rows[:first])

    # the same flight with the standard atmosphere and fresh water pinned
    pinned = {"target_depth_m": 5.0, "telemetry": {"surface_pa": 101325.0, "spec_grav": 1.0}}
    off, _, _ = _fly(loop, tools, pinned, "pinned")
    mean_surface = sum(off["surface"]) / len(off["surface"])
    assert mean_surface == pytest.approx(STANDARD_ERROR_M, abs=0.01)
    print(
        f"surface depth error: FC reference {worst_surface * 100:.2f} cm, "
        f"standard pinned {mean_surface * 100:.1f} cm; at 5 m: FC {worst_5m * 100:.2f} cm"
    )


def test_reversed_servo_in_config_is_warned_and_nothing_moves_for_it(loop, tools) -> None:
    config = {"target_depth_m": 5.0, "output": {"pwm": {"reversed": True}}, "engaged": False,
              "record": {"tlog": str(loop.tmp / "t.tlog")}}  # fmt: skip
    scen = tools.scenario_file(loop.tmp, SCENARIO.replace("30.0", "6.0"), "short.yaml")
    sitl = loop.sitl(scenario=scen)
    svc = loop.service(config=config)
    assert tools.finish(sitl, svc, 40) == 0, svc.output()[-3000:]
    out = svc.output()
    assert "servo mapping mismatch" in out, out[-3000:]
    assert "SERVO9_REVERSED = 0, output.pwm.reversed = true" in out
    # the STATUSTEXT went out on the wire, and no command but trim (engaged: false)
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(loop.tmp / "t.tlog"))
    texts, pwms = [], set()
    while (m := mlog.recv_match(type=["STATUSTEXT", "COMMAND_LONG"])) is not None:
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191:
            texts.append(m.text)
        elif m.get_type() == "COMMAND_LONG" and m.command == 183:  # DO_SET_SERVO
            pwms.add(round(m.param2))
    assert any("REVERSED" in t for t in texts), texts
    assert pwms == {1500}, pwms
