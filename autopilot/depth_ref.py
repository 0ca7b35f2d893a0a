"""The depth reference and the flight controller's parameters read at start.

The reference (docs/service.md "Depth reference"): pinned by the config, else the flight
controller's ``BAROn_GND_PRESS`` / ``BARO_SPEC_GRAV``, else a surface calibration. Until
it is known the telemetry has no depth (failsafe), so nothing flies on a guess. Once the
vehicle is found the ``fc_params`` task (:meth:`DepthReferenceKeeper.run`) reads the
output's mapping (warns on a mismatch with the config, never moves the fin) and the
reference, and the reference again after each barometer calibration the vehicle
reports; a broadcast of those parameters, or the surface calibration's readings, change
it in between (:meth:`DepthReferenceKeeper.on_message`).
"""

from __future__ import annotations

import asyncio
import math
from collections import Counter
from typing import Any

from autopilot import config as config_mod
from autopilot.config import OutputConfig, TelemetryConfig
from autopilot.link import mavlink
from autopilot.telemetry import Telemetry
from autopilot.vehicle_params import (
    BARO_CALIBRATION_KINDS,
    BARO_EXTERNAL,
    DepthReference,
    ParamClient,
    SurfaceCalibration,
    baro_param_names,
    depth_baro,
    depth_reference,
    is_baro_calibration,
    read_startup_params,
    reference_disagrees,
    reference_shift_m,
    resolve_reference,
)
from auv_common.pressure import PA_PER_M_FRESH_WATER

FC_PARAMS_RETRY_S = 5.0  # a failed re-read of the depth reference is tried again after this
# The vehicle messages on_message reads (the rest skip the call).
REFERENCE_KINDS = frozenset(("PARAM_VALUE", "SCALED_PRESSURE2", *BARO_CALIBRATION_KINDS))


class DepthReferenceKeeper:
    """The depth reference of one vehicle, set on ``telemetry.depth_ref``; announces
    each change (STATUSTEXT through ``gcs``), counts into ``stats``."""

    def __init__(
        self,
        tel_cfg: TelemetryConfig,
        out_cfg: OutputConfig,
        link: Any,
        vehicle: tuple[int, int],
        telemetry: Telemetry,
        gcs: Any,
        stats: Counter[str],
        log: Any,
        input_events: list[str],
    ) -> None:
        self.tel_cfg = tel_cfg
        self.out_cfg = out_cfg
        self.telemetry = telemetry
        self.gcs = gcs
        self.stats = stats
        self.log = log
        self.fc_params = ParamClient(link, *vehicle, on_refused=self.refused)
        # Outside values refused or held: the next record row's input_event (shared).
        self.input_events = input_events
        self._ref_held: DepthReference | None = None  # a large change, until the surface
        self.baro = depth_baro(tel_cfg.depth_source)
        self._fc_depth: DepthReference | None = None
        self._fc_silent = False  # the flight controller answered no valid GND_PRESS
        self._fc_depth_used: DepthReference | None = None  # the one depth_ref came from
        self._surface_cal: SurfaceCalibration | None = None
        self.vehicle_seen = asyncio.Event()  # set on the vehicle's first heartbeat
        self.baro_recal = asyncio.Event()  # set when the barometers are calibrated again
        # Set once the start-up read is done and its reference applied (the lockstep
        # clock's start gate: the first frame's tick waits for it).
        self.started = asyncio.Event()
        self.telemetry.depth_ref = self.reference()

    def reference(self) -> DepthReference | None:
        """The reference to decode depth with now (None: not known yet)."""
        tel = self.tel_cfg
        if self.baro is None:  # the flight controller sends depth already converted
            return None
        cal = self._surface_cal.result if self._surface_cal is not None else None
        fc, silent = self._fc_depth, self._fc_silent
        return resolve_reference(tel.surface_pa, tel.spec_grav, fc, cal, silent)

    def refused(self, name: str, why: str) -> None:
        """A flight-controller value outside its declared bounds: the last good one stays."""
        self.stats["refused_fc_param"] += 1
        if not name.startswith("SERVO"):  # the output's are in the one "Mapping:" text
            self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, why)
        self.log.warning("flight controller parameter refused", name=name, reason=why)
        self.input_events.append(f"fc_param_refused: {why}")

    def apply(self) -> None:
        """Decode depth with the reference in force now; a change that moves the measured
        depth by more than ``telemetry.depth_ref_step_max_m`` is held until the surface
        (docs/service.md "Depth reference")."""
        ref = self.reference()
        if ref is None or ref == self.telemetry.depth_ref:
            self._ref_held = None
            return
        old = self.telemetry.depth_ref
        tel, tel_cfg, depth = self.telemetry, self.tel_cfg, self.telemetry.depth
        shift = 0.0
        if old is not None and tel.press_hpa and tel.fc_depth_m:  # two sources: cross-check
            (press, f1), (fc_depth, f2) = tel.press_hpa, tel.fc_depth_m
            why = None
            if tel.frames - min(f1, f2) <= 2:  # both of the last frames
                why = reference_disagrees(old, ref, press, fc_depth, tel_cfg.depth_ref_step_max_m)
            if why is not None:
                self._fc_depth = self._fc_depth_used  # the last good one stays
                self.refused("depth reference", why)
                return
        if old is not None:
            z = depth.value if depth is not None and depth.valid else math.nan
            shift = reference_shift_m(old, ref, z if math.isfinite(z) else 0.0)
            if shift > tel_cfg.depth_ref_step_max_m and not z < tel_cfg.depth_ref_surface_m:
                if ref != self._ref_held:  # said once per held value
                    self._ref_held = ref
                    self.stats["depth_reference_held"] += 1
                    text = (
                        f"Depth ref {ref.surface_pa:.0f} Pa SG {ref.spec_grav:.3f} held until "
                        f"surface: moves depth {shift:.2f} m > {tel_cfg.depth_ref_step_max_m:g} m"
                    )
                    self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, text)
                    self.log.warning("depth reference held", surface_pa=ref.surface_pa,
                                     spec_grav=ref.spec_grav, shift_m=shift, depth_m=z)  # fmt: skip
                    self.input_events.append(f"depth_ref_held: {shift:.2f} m at {z:.2f} m")
                return
        large = shift > tel_cfg.depth_ref_step_max_m
        if large or self._ref_held is not None:
            self.input_events.append(f"depth_ref_applied: {shift:.2f} m")
        self._ref_held = None
        self._fc_depth_used = self._fc_depth
        self.telemetry.depth_ref = ref
        self.stats["depth_reference_changes"] += 1
        text = f"Depth ref {ref.surface_pa:.0f} Pa SG {ref.spec_grav:.3f} ({ref.source})"
        if large:
            text += f": depth moved {shift:.2f} m"
        severity = mavlink.MAV_SEVERITY_WARNING if large else mavlink.MAV_SEVERITY_INFO
        self.gcs.statustext(severity, text)
        self.log.info(
            "depth reference", surface_pa=ref.surface_pa, spec_grav=ref.spec_grav,
            source=ref.source, previous_pa=old.surface_pa if old else None,
        )  # fmt: skip

    def on_message(self, msg: Any, kind: str) -> None:
        """Vehicle messages that bear on the depth reference: a calibration reported (read
        it again), a GND_PRESS/SPEC_GRAV broadcast, the surface calibration's readings."""
        if kind == "PARAM_VALUE":
            name = self.fc_params.on_message(msg)  # None: refused (said) or not ours
            if self.baro is not None and name in baro_param_names(self.baro):
                fc = depth_reference(self.fc_params.values, self.baro)
                known = self._fc_depth is not None or self._fc_silent  # first read done
                if fc is not None and known and fc != self._fc_depth:
                    # a broadcast after a calibration or a PARAM_SET, or a late answer
                    self._fc_depth = fc
                    self.apply()
        elif is_baro_calibration(msg):
            self.log.info("flight controller barometer calibration: reading it again")
            self.baro_recal.set()
        elif kind == "SCALED_PRESSURE2" and self._ref_held is not None:
            self.apply()  # a held change: applied once at the surface
        elif kind == "SCALED_PRESSURE2" and self._surface_cal is not None:
            cal = self._surface_cal
            if cal.result is None and cal.feed(float(msg.press_abs) * 100.0) is not None:
                self.apply()

    async def run(self) -> None:
        """The ``fc_params`` task: read the flight controller's parameters once it is found,
        and the depth reference again after each barometer calibration it reports."""
        await self.vehicle_seen.wait()
        out, tel = self.out_cfg, self.tel_cfg
        got = await read_startup_params(
            self.fc_params, out.servo, out.pwm, out.form, out.rc_channel,
            baro=self.baro or BARO_EXTERNAL, timeout_s=tel.fc_params_timeout_s,
            attempts=tel.fc_params_attempts,
        )  # fmt: skip
        self.servo_report(got.values, got.mismatches)
        self._fc_depth = got.depth
        if self.baro is not None and got.depth is None:
            self.start_surface_calibration()
        self.apply()
        self.started.set()
        while True:
            await self.baro_recal.wait()
            self.baro_recal.clear()
            if self.baro is None:
                continue
            names = baro_param_names(self.baro)
            values = await self.fc_params.read(
                names, timeout_s=tel.fc_params_timeout_s, attempts=tel.fc_params_attempts
            )
            fc = depth_reference(values, self.baro)
            if fc is None:
                self.log.warning("depth reference re-read unanswered or refused: keeping the "
                                 "current one")  # fmt: skip
                await asyncio.sleep(FC_PARAMS_RETRY_S)
                continue
            self._fc_depth = fc
            self.apply()

    def servo_report(self, values: dict[str, Any], mismatches: list[str]) -> None:
        """Warn (log + STATUSTEXT) on every disagreement of the output's mapping."""
        out = self.out_cfg
        if out.form == "actuator":  # PX4: no SERVOn_* parameters to compare
            return
        refused = any(m.startswith(f"SERVO{out.servo}_") and " refused" in m for m in mismatches)
        if not refused and not any(k.startswith(f"SERVO{out.servo}_") for k in values):
            self.log.warning("flight controller did not report the output's parameters",
                             servo=out.servo)  # fmt: skip
            self.gcs.statustext(
                mavlink.MAV_SEVERITY_WARNING, f"SERVO{out.servo} params not reported"
            )
            return
        for m in mismatches:
            self.stats["servo_mismatch"] += 1
            self.log.warning("servo mapping mismatch", detail=m)
        if mismatches:  # one text (chunked): the event budget stays for what follows
            self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"Mapping: {'; '.join(mismatches)}")
        if not mismatches:
            self.log.info("servo mapping agrees with the flight controller", servo=out.servo)

    def start_surface_calibration(self) -> None:
        """No GND_PRESS from the flight controller: average readings at the surface."""
        tel = self.tel_cfg
        self._fc_silent = True
        if tel.surface_pa is not None:
            return  # pinned: nothing to calibrate
        grav = tel.spec_grav if tel.spec_grav is not None else 1.0
        self._surface_cal = SurfaceCalibration(
            tel.surface_cal_samples,
            tel.surface_cal_spread_m * PA_PER_M_FRESH_WATER * grav,
            *config_mod.SURFACE_PA_RANGE,
        )
        text = f"No BARO{self.baro}_GND_PRESS: surface calibration"
        self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, text)
        self.log.warning(
            "flight controller has no depth reference: surface calibration (vehicle at "
            "the surface)", samples=tel.surface_cal_samples,
        )  # fmt: skip
