"""``autopilot identify``: the manoeuvre flown by the real service, the fit, OUT.yaml.

The service (:class:`autopilot.service.Service`) flies as in ``autopilot run`` (the same
link, telemetry, failsafes, output and authority monitor), the configured controller
holding ``--depth-m`` with the manoeuvre's input added to its fin
(:class:`~autopilot.identify.excited.ExcitedController`). Its per-tick record feeds the
state machine (:mod:`~autopilot.identify.manoeuvre`) through ``Service.on_tick``; when it
is done the service stops (elevator safe), both model structures are fitted
(:mod:`~autopilot.identify.fit`) on the first two thirds and judged on the last third, and
OUT.yaml is IN with ``control.vehicle`` replaced. A coefficient is taken only when the fit
*determines* it (its 95 % interval excludes zero, has the configured sign and is narrower
than its magnitude): a level hold ties heave to pitch, so the restoring and damping terms
are often not separable there while the fin's effectiveness is (docs/identify.md).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import math
import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from autopilot import config as config_mod
from autopilot import logs
from autopilot.control.factory import make_controller
from autopilot.control.model import nominal_params
from autopilot.identify import fit as fitmod
from autopilot.identify.excited import ExcitedController
from autopilot.identify.manoeuvre import Manoeuvre, design
from auv_common.settings import ConfigError

EXIT_OK, EXIT_BAD, EXIT_ABORTED = 0, 1, 2
COLUMNS = ("t_s", "depth_m", "pitch_rad", "pitch_rate_radps", "elevator_applied_rad", "speed_mps")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``identify`` subcommand's options."""
    p.add_argument("--config", help="service YAML to start from (IN; default: built-in defaults)")
    p.add_argument("--connect", help="MAVLink connection string (overrides link.connect)")
    p.add_argument("--clock", choices=("wall", "vehicle"), help="overrides clock")
    p.add_argument("--out", required=True, help="write the identified service config here")
    p.add_argument("--depth-m", type=float, default=5.0, help="identification depth (5 m)")
    p.add_argument("--band-m", type=float, default=1.5, help="depth band around it (1.5 m)")
    p.add_argument(
        "--pitch-limit-deg", type=float, default=None,
        help="pitch envelope of the manoeuvre (default: the governor's pitch limit)",
    )  # fmt: skip
    p.add_argument("--repetitions", type=int, default=6, help="3-2-1-1 sequences per speed")
    p.add_argument(
        "--speeds", type=float, nargs="+", default=None,
        help="fly the manoeuvre at each of these speeds in turn (needs a measured speed: "
        "telemetry.speed_source vfr_hud or vfr_hud_airspeed); default: the current speed",
    )  # fmt: skip
    p.add_argument("--record", help="flight record of the manoeuvre (overrides record.path)")
    p.add_argument("--report", help="fit report JSON (default: OUT with .json)")


class Session:
    """The manoeuvres to fly (one per speed) and the ticks recorded while they are flown."""

    def __init__(self, manoeuvres: list[Manoeuvre], speeds: list[float | None]) -> None:
        self.manoeuvres = manoeuvres
        self.speeds = speeds
        self.index = 0
        self.rows: list[tuple[float, ...]] = []
        self.speed_tolerance_mps = 0.1

    @property
    def current(self) -> Manoeuvre:
        return self.manoeuvres[min(self.index, len(self.manoeuvres) - 1)]

    # what ExcitedController reads
    @property
    def excitation_rad(self) -> float:
        return self.current.excitation_rad

    @property
    def target_offset_m(self) -> float:
        return self.current.target_offset_m

    @property
    def open_loop(self) -> bool:
        return self.current.open_loop

    @property
    def finished(self) -> bool:
        return self.current.phase == "aborted" or self.index >= len(self.manoeuvres)

    def on_row(self, row: dict[str, Any]) -> None:
        """One tick of the service's record."""
        if self.finished:
            return
        self.rows.append(tuple(float(row[c]) for c in COLUMNS))
        m = self.current
        want = self.speeds[self.index]
        speed = float(row["speed_mps"])
        if want is not None and m.phase == "descend" and not abs(speed - want) <= \
                self.speed_tolerance_mps:  # fmt: skip
            m._settled_since = None  # not at this manoeuvre's speed yet: keep holding
        lost = float(row.get("authority_health", 0.0)) >= 2.0
        m.update(float(row["t_s"]), float(row["depth_m"]), float(row["pitch_rad"]),
                 str(row["mode"]), lost)  # fmt: skip
        if m.phase == "done":
            self.index += 1


def _segments(session: Session) -> list[tuple[list[fitmod.Segment], list[fitmod.Segment]]]:
    """Per manoeuvre: (training, held-out) segments, the last third of its windows held out."""
    data = np.asarray(session.rows, dtype=float)
    out = []
    for m in session.manoeuvres:
        segs = []
        for w in m.windows:
            sel = (data[:, 0] >= w.start_s) & (data[:, 0] < w.end_s)
            segs.append(fitmod.Segment(*(data[sel, i] for i in range(len(COLUMNS)))))
        n_train = max(1, len(segs) - max(1, len(segs) // 3))
        out.append((segs[:n_train], segs[n_train:]))
    return out


def _determined(value: float, half: float, configured: float) -> bool:
    """The 95 % interval excludes zero, is narrower than the value, and has its sign."""
    return (
        math.isfinite(value) and math.isfinite(half) and 2.0 * half < abs(value)
        and math.copysign(1.0, value) == math.copysign(1.0, configured)
    )  # fmt: skip


def identify_model(
    cfg: config_mod.ServiceConfig, session: Session
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the ``control.vehicle`` mapping for OUT, the report) from a finished session."""
    parts = _segments(session)
    train = [s for tr, _ in parts for s in tr]
    held = [s for _, h in parts for s in h]
    dt = cfg.period_s
    tau = cfg.control.identifier.fin_tau_s
    v = cfg.control.vehicle
    inertia = v.iyy_kgm2 - v.m_qdot_kgm2
    report: dict[str, Any] = {"tick_s": dt, "fin_tau_s": tau, "inertia_kgm2": inertia,
                              "structures": {}}  # fmt: skip
    fits = {}
    for structure in fitmod.STRUCTURES:
        f = fitmod.fit_pitch(train, structure, dt, tau)
        fits[structure] = f
        pred = fitmod.prediction_error_rad(f, held, tau) if held else math.nan
        speeds = f.speeds_mps
        report["structures"][structure] = {
            "parameters": {n: {"value": f.value(n), "ci95": f.half_width95(n)} for n in f.names},
            "residual_rms_radps2": f.residual_rms,
            "samples": f.samples,
            "speeds_mps": list(speeds),
            "held_out_pitch_error_1s_deg": math.degrees(pred),
            "continuous_at_speed": {
                f"{u:g}": dict(zip(("alpha_q", "alpha_th", "beta"), f.continuous(u), strict=True))
                for u in speeds
            },
        }
    chosen = fits["paper"]
    coeffs = fitmod.vehicle_coefficients(chosen, inertia, v.weight_n)
    vehicle = dataclasses.asdict(v)
    kept = {}
    for key, (value, half) in coeffs.items():
        configured = getattr(v, key)
        ok = _determined(value, half, configured if key != "zg_m" else 1.0)
        if key == "zg_m" and not 0.0 <= value <= 1.0:
            ok = False
        kept[key] = {"identified": value, "ci95": half, "configured": configured,
                     "written": value if ok else configured, "determined": ok}  # fmt: skip
        if ok:
            vehicle[key] = value
    speeds = chosen.speeds_mps
    vehicle["nominal_speed_mps"] = float(speeds[0]) if len(speeds) == 1 else v.nominal_speed_mps
    report["written"] = kept
    report["model_structure_written"] = "paper"
    report["manoeuvres"] = [
        {
            "windows": [dataclasses.asdict(w) for w in m.windows],
            "interruptions": m.interruptions,
            "max_abs_pitch_deg": math.degrees(m.max_abs_pitch_rad),
            "max_depth_error_m": m.max_depth_error_m,
            "pitch_limit_deg": math.degrees(m.cfg.pitch_limit_rad),
            "depth_band_m": m.cfg.depth_band_m,
            "depth_m": m.cfg.depth_m,
            "amplitude_deg": math.degrees(m.cfg.amplitude_rad),
            "pulse_s": m.cfg.pulse_s,
        }
        for m in session.manoeuvres
    ]
    return vehicle, report


def write_out(in_path: str | None, out_path: Path, vehicle: dict[str, Any], note: str) -> None:
    """IN (its YAML mapping, every other key kept) with ``control.vehicle`` replaced."""
    data: dict[str, Any] = {}
    if in_path:
        data = yaml.safe_load(Path(in_path).read_text(encoding="utf-8")) or {}
    control = data.get("control") or {}
    control["vehicle"] = {k: float(val) for k, val in vehicle.items()}
    data["control"] = control
    text = note + yaml.safe_dump(data, sort_keys=False)
    tmp = out_path.with_name(out_path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    config_mod.load(str(tmp))  # what `autopilot run --config OUT` will load: it must
    tmp.replace(out_path)


def _session(cfg: config_mod.ServiceConfig, args: argparse.Namespace) -> Session:
    control = cfg.control
    limit = (math.radians(args.pitch_limit_deg) if args.pitch_limit_deg is not None
             else control.governor.theta_max_rad)  # fmt: skip
    speeds: list[float | None] = list(args.speeds) if args.speeds else [None]
    manoeuvres = []
    for s in speeds:
        u = s if s is not None else cfg.telemetry.speed_mps
        p = nominal_params(control.vehicle, u)
        manoeuvres.append(Manoeuvre(design(
            depth_m=args.depth_m, alpha_th=p.alpha_th, beta=p.beta,
            fin_limit_rad=control.law.elevator_limit_rad, pitch_limit_rad=limit,
            depth_band_m=args.band_m, repetitions=args.repetitions,
        )))  # fmt: skip
    return Session(manoeuvres, speeds)


def _check_args(cfg: config_mod.ServiceConfig, args: argparse.Namespace) -> str | None:
    fs, g = cfg.failsafe, cfg.gcs
    lo, hi = args.depth_m - args.band_m, args.depth_m + args.band_m
    if not (math.isfinite(args.depth_m) and args.band_m > 0.25):
        return "--band-m must be above the 0.25 m settling band"
    if lo < fs.min_depth_m:
        return (f"--depth-m {args.depth_m:g} - --band-m {args.band_m:g} is shallower than "
                f"failsafe.min_depth_m {fs.min_depth_m:g}")  # fmt: skip
    if hi > min(fs.max_depth_m, g.target_max_m):
        return f"--depth-m {args.depth_m:g} + --band-m {args.band_m:g} is beyond the depth envelope"
    if args.speeds and cfg.telemetry.speed_source == "config":
        return ("--speeds needs a measured speed: telemetry.speed_source is config "
                "(set vfr_hud or vfr_hud_airspeed)")  # fmt: skip
    if args.repetitions < 2:
        return "--repetitions must be at least 2 (one is held out)"
    return None


def main(args: argparse.Namespace) -> int:
    """Run ``autopilot identify``; 0 with OUT written, 1 bad input, 2 manoeuvre aborted."""
    from autopilot.cli import _print_problems
    from autopilot.service import Service
    from autopilot.service import run as run_loop
    from auv_common.wire import parse_url

    try:
        cfg = config_mod.load(args.config)
        link, record = cfg.link, cfg.record
        if args.connect:
            link = dataclasses.replace(link, connect=args.connect)
        if args.record:
            record = dataclasses.replace(record, path=args.record)
        changes: dict[str, Any] = {"link": link, "record": record, "engaged": True,
                                   "target_depth_m": args.depth_m}  # fmt: skip
        if args.clock:
            changes["clock"] = args.clock
        cfg = dataclasses.replace(cfg, **changes)
        parse_url(cfg.link.connect, cfg.link.baud)
        problems = config_mod.check(cfg, "command line")
        if problems:
            raise ConfigError(problems)
    except ConfigError as exc:
        _print_problems(exc)
        return EXIT_BAD
    except ValueError as exc:
        print(f"autopilot identify: {exc}", file=sys.stderr)
        return EXIT_BAD
    problem = _check_args(cfg, args)
    if problem:
        print(f"autopilot identify: {problem}", file=sys.stderr)
        return EXIT_BAD
    logs.configure(cfg.log_level)
    log = logs.get("identify")
    session = _session(cfg, args)
    limit = cfg.control.law.elevator_limit_rad

    def factory(control: Any, name: str) -> Any:
        return ExcitedController(make_controller(control, name), session, limit)  # type: ignore[arg-type]

    async def fly() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        service = Service(cfg, controller_factory=factory)

        def on_tick(_tick: Any, row: dict[str, Any]) -> None:
            before = (session.index, session.current.phase)
            session.on_row(row)
            if (session.index, session.current.phase) != before:
                log.info("manoeuvre", index=session.index, phase=session.current.phase,
                         t_s=row["t_s"])  # fmt: skip
            if session.finished:
                stop.set()

        service.on_tick = on_tick
        return await service.run(stop)

    try:
        code = run_loop(fly())
    except OSError as exc:
        log.error("cannot start", error=str(exc))
        return EXIT_BAD
    if code != 0:
        return code
    m = session.current
    if m.phase == "aborted":
        print(f"autopilot identify: aborted: {m.reason}; nothing written", file=sys.stderr)
        return EXIT_ABORTED
    if not session.finished:
        print("autopilot identify: stopped before the manoeuvre ended; nothing written",
              file=sys.stderr)  # fmt: skip
        return EXIT_ABORTED
    try:
        vehicle, report = identify_model(cfg, session)
    except ValueError as exc:
        print(f"autopilot identify: the fit failed: {exc}; nothing written", file=sys.stderr)
        return EXIT_ABORTED
    out = Path(args.out)
    report_path = Path(args.report) if args.report else out.with_suffix(".json")
    note = "".join(
        f"# identified by `autopilot identify`: {k} = {w['written']:.6g}"
        + (f" (fit {w['identified']:.4g} +- {w['ci95']:.2g}, 95 %)\n" if w["determined"]
           else f" kept from the input (fit {w['identified']:.4g} +- {w['ci95']:.2g}: "
           "not determined)\n")
        for k, w in report["written"].items()
    )  # fmt: skip
    note += f"# fit report: {report_path.name}\n"
    write_out(args.config, out, vehicle, note)
    report_path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _print_summary(report, out, report_path)
    return EXIT_OK


def _print_summary(report: dict[str, Any], out: Path, report_path: Path) -> None:
    for name, s in report["structures"].items():
        params = ", ".join(f"{k} {p['value']:.4g} +- {p['ci95']:.2g}"
                           for k, p in s["parameters"].items())  # fmt: skip
        print(
            f"{name}: {params}; residual RMS {s['residual_rms_radps2']:.3g} rad/s^2; "
            f"held-out pitch error (1 s ahead) {s['held_out_pitch_error_1s_deg']:.3g} deg"
        )
    for k, w in report["written"].items():
        state = "identified" if w["determined"] else "kept (not determined)"
        print(f"  {k}: {w['written']:.6g} ({state}; configured {w['configured']:.6g})")
    print(f"wrote {out} and {report_path}")
