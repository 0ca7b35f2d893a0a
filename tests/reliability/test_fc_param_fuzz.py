"""A flight controller that sends NaN, infinities, huge, absurd or wrongly typed values for
every parameter the service reads: at start (``SERVO9_FUNCTION/MIN/MAX/TRIM/REVERSED``,
``BARO2_GND_PRESS``, ``BARO_SPEC_GRAV``, the startup read) and in flight (the depth
reference, broadcast). ``autopilot run`` in lockstep against ``auv-sitl`` whose scenario
makes its flight controller lie (``fc_param`` events). The service keeps running: each
value refused with a WARNING naming it, the configured fallback (the surface calibration,
the standard specific gravity) flown, the dive to 10 m made."""

from __future__ import annotations

import itertools

import pytest

from tests.support.flight import commands_out_of_limits

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(300)]

STARTUP = [f"SERVO9_{f}" for f in ("FUNCTION", "MIN", "MAX", "TRIM", "REVERSED")]
BARO = ["BARO2_GND_PRESS", "BARO_SPEC_GRAV"]
# (label, value as text, param_type) of each kind of lie; "typed" sends a REAL32 with a
# fraction for an integer parameter and an INT32 for a REAL32 one
KINDS = [
    ("nan", "nan", "own"),
    ("inf", "inf", "own"),
    ("-inf", "-inf", "own"),
    ("huge", "3e38", "own"),
    ("absurd", "-1000", "own"),
    ("typed", "1500.5", "typed"),
]
# Still at the surface, propeller off, as the surface calibration needs it (at speed with
# the fin at trim the vehicle pitches down and dives, and a buoyant one rises out of the
# simulated water: never still, never calibrated); the propeller starts at 3 s, just after
# the 2.5 s calibration (a fin held at its stop without speed for a second is a lost plane
# to the authority monitor), then the dive. No noise: the
# calibration's 0.1 m spread is 5 sigma of the 2 cm noise, often broken in 50 readings.
DIVE = """\
initial: {{depth_m: 0.0, pitch_deg: 0.0, speed_mps: 0.0}}
events:
  - {{time_s: 0.0, kind: depth_target, depth_m: 10.0}}
  - {{time_s: 3.0, kind: set_speed, speed_mps: 1.5}}
{lies}"""


def _lie(t: float, name: str, value: str, ptype: str) -> str:
    if ptype == "typed":
        ptype = "real32" if name.startswith("SERVO") else "int32"
        value = value if name.startswith("SERVO") else "1"
    return (
        f"  - {{time_s: {t}, kind: fc_param, name: {name}, value: '{value}', "
        f"param_type: {ptype}}}\n"
    )


@pytest.mark.parametrize(("label", "value", "ptype"), KINDS, ids=[k[0] for k in KINDS])
def test_lying_parameter_values_never_stop_the_service(
    rig, reliability, label: str, value: str, ptype: str
) -> None:
    later = [k for k in KINDS if k[0] != label]
    lies = "".join(_lie(0.0, n, value, ptype) for n in [*STARTUP, *BARO])
    in_flight = list(itertools.product((20.0, 25.0), BARO))
    for (t, name), (_, v, p) in zip(in_flight, itertools.cycle(later), strict=False):
        lies += _lie(t, name, v, p)
    body = DIVE.format(lies=lies)
    flown = rig.fly(body, 45.0, {"target_depth_m": 10.0}, label, tap=True, noise=False)
    log = flown.svc.output()
    texts = flown.texts
    joined = "".join(texts)  # STATUSTEXT chunks (above 50 characters) joined again
    refused = joined.count(" refused")
    tail = [r for r in flown.truth if r["t_s"] >= 40.0]
    worst = max(abs(r["depth_m"] - 10.0) for r in tail)
    out = commands_out_of_limits(flown.rows, flown.truth)
    reliability.add(
        f"fc parameters: {label}",
        inputs_tried=len(STARTUP) + len(BARO) + len(in_flight),
        faults_injected=len(STARTUP) + len(BARO) + len(in_flight),
        survived="Traceback" not in log,
        commands_out_of_limits=out,
        records_lost=0,
        note=f"{refused} refusals said; depth {worst:.3f} m off at the end",
    )
    assert "Traceback" not in log and "task failed" not in log, log[-3000:]
    # every lying value said: the startup read's seven, and the broadcasts in flight
    for name in [*STARTUP, *BARO]:
        said = f"{name} {float(value):g}" if ptype == "own" else f"{name} "
        assert said in joined, (name, texts)
    # (the servo parameters' refusals share one Mapping message, named above one by one;
    # each baro value, at start and in flight, is refused in its own)
    assert refused >= len(BARO) + len(in_flight), texts
    # the fallback the service says it flies: a surface calibration, then the dive
    assert "No BARO2_GND_PRESS: surface calibration" in texts, texts
    assert any(t.startswith("Depth ref") and "surface calibration" in t for t in texts), texts
    assert out == 0
    assert all(r["mode"] == "control" for r in flown.rows[-200:])
    assert worst < 0.3, worst
