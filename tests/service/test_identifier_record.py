"""Identifier health in the flight record: the tick the controller's status
says fallback is a row with ``identifier_change: fallback``, the tick it says the
estimates are back is ``reengaged``; every other row is empty, so the rows' ``t_s`` are
the times of the changes. The speed handed to the controller is the row's ``speed_mps``."""

from __future__ import annotations

import math

from autopilot.clock import Tick
from autopilot.link import mavlink
from autopilot.output import Sent
from auv_common.pressure import depth_to_press_hpa
from auv_common.record import read


class _Wire:
    form = "servo"
    limit_rad = math.radians(20)

    def command(self, angle_rad: float) -> Sent:
        return Sent(angle_rad, 1500.0)


def test_fallback_and_reengagement_are_recorded_at_the_tick_they_happen(
    make_config, tiny, make_decoded, tmp_path
) -> None:
    from autopilot.service import Service

    path = tmp_path / "flight.jsonl"
    cfg = make_config(9, clock="vehicle", target_depth_m=5.0, record={"path": str(path)})
    ctrl = tiny(name="asmc")
    svc = Service(cfg, controller_factory=lambda c, n: ctrl)
    svc.pilot.output = _Wire()
    texts: list[str] = []
    svc.gcs.statustext = lambda sev, text: texts.append(text)  # type: ignore[method-assign]
    for k in range(12):
        ms = 50 * k
        ctrl.fallback = 4 <= k < 9  # diverged from tick 4, back from tick 9
        for msg in (
            mavlink.MAVLink_attitude_message(ms, 0, 0.01 + 1e-5 * k, 0, 0, 0.001 * k, 0),
            mavlink.MAVLink_scaled_pressure2_message(
                ms, depth_to_press_hpa(5.0 + 1e-3 * k, 101325.0, 1.0), 0, 2000
            ),
            mavlink.MAVLink_system_time_message(0, ms),
        ):
            svc.dispatch(make_decoded(msg), ms / 1000.0)
        svc.tick(Tick(k, ms / 1000.0, 0.05, 0.0, vehicle_ms=ms))
    svc.record.close()
    rows = read(path)
    changes = [(r["t_s"], r["identifier_change"]) for r in rows if r["identifier_change"]]
    assert changes == [(0.2, "fallback"), (0.45, "reengaged")]
    assert [r["fallback"] for r in rows][3:10] == [False, True, True, True, True, True, False]
    assert "Identifier fallback: nominal model" in texts
    assert "Identifier estimates back in use" in texts
    controlled = [r for r in rows if r["mode"] == "control"]
    assert controlled and all(r["speed_mps"] == 1.5 for r in controlled)  # configured speed
