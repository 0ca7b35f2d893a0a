"""``autopilot fin-check``: is the stern plane wired and mapped as the config says?

A reversed servo makes the vehicle dive when it should climb, and a wrong output number or
an output assigned to a motor means the elevator never moves. Before the first dive (the
vehicle disarmed, or ``--bench``) this reads the flight controller's
``SERVOn_FUNCTION/MIN/MAX/TRIM/REVERSED`` of ``output.servo``
(:mod:`autopilot.vehicle_params`), commands a small nose-down and then a nose-up fin with
``MAV_CMD_DO_SET_SERVO``, reads ``SERVO_OUTPUT_RAW`` back after each, returns the fin to
trim and prints one verdict. Exit 0 only for ``mapping consistent``, 1 for a verdict on the
mapping, 2 when the check could not run or conclude. The verdicts and what each means:
docs/usage.md "Running the pieces by hand". Unsigned MAVLink only.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import config as config_mod
from autopilot.link import Link
from autopilot.vehicle_params import (
    ParamClient,
    ServoParams,
    servo_mismatches,
    servo_param_names,
    servo_params,
)
from auv_common.settings import ConfigError

EXIT_CONSISTENT, EXIT_INCONSISTENT, EXIT_CANNOT_RUN = 0, 1, 2
PWM_TOLERANCE_US = 2  # SERVO_OUTPUT_RAW may differ from the command by rounding
_RESULT_NAMES = {
    value: entry.name.removeprefix("MAV_RESULT_")
    for value, entry in mavlink.enums["MAV_RESULT"].items()
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``fin-check`` options (the subparser is made in :mod:`autopilot.cli`)."""
    p.add_argument("--config", help="service YAML (default: built-in defaults)")
    p.add_argument("--connect", help="MAVLink connection string (overrides link.connect)")
    p.add_argument(
        "--bench",
        action="store_true",
        help="the vehicle is on the bench (out of the water): allow the check while armed",
    )
    p.add_argument(
        "--angle-deg", type=float, default=5.0, help="fin deflection each way (default 5)"
    )
    p.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the vehicle (default 10)"
    )


class CannotRun(Exception):
    """The check could not be done (the message says why)."""


@dataclass
class Step:
    """One commanded fin position and what came back."""

    label: str
    pwm_us: int
    result: int | None = None
    outputs: list[int] = field(default_factory=list)  # SERVO_OUTPUT_RAW servo1..16 after it


@dataclass
class Report:
    servo: int
    fc: ServoParams
    mismatches: list[str]
    steps: list[Step]
    texts: list[str]
    verdict: str = ""
    detail: list[str] = field(default_factory=list)


class _Session:
    """The link to the flight controller and what it sent back."""

    def __init__(self, cfg: config_mod.ServiceConfig) -> None:
        lc = cfg.link
        self.cfg = cfg
        self.target = (lc.vehicle_system, lc.vehicle_component)
        self.link = Link(
            lc.connect,
            on_message=self._on_message,
            source_system=lc.source_system,
            source_component=lc.source_component,
            baud=lc.baud,
        )
        self.params = ParamClient(self.link, *self.target)
        self.heartbeat: Any = None
        self.servo_raw: Any = None
        self.servo_raw_seq = 0
        self.acks: list[Any] = []
        self.texts: list[str] = []
        self._event = asyncio.Event()

    def _on_message(self, msg: Any, _t_rx: float) -> None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            self.heartbeat = msg
        elif mtype == "SERVO_OUTPUT_RAW":
            self.servo_raw = msg
            self.servo_raw_seq += 1
        elif mtype == "COMMAND_ACK":
            self.acks.append(msg)
        elif mtype == "STATUSTEXT":
            self.texts.append(str(msg.text).rstrip("\0"))
        self.params.on_message(msg)
        self._event.set()

    async def wait(self, pred: Any, timeout_s: float) -> bool:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not pred():
            left = deadline - loop.time()
            if left <= 0:
                return False
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), left)
            except TimeoutError:
                return bool(pred())
        return True

    def send_heartbeat(self) -> None:
        self.link.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
        )

    async def command(self, command: int, *params: float, timeout_s: float = 2.0) -> int | None:
        """COMMAND_LONG to the flight controller; its MAV_RESULT (None: no ack, twice)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for confirmation in range(2):
            self.acks.clear()
            self.link.send(
                mavlink.MAVLink_command_long_message(*self.target, command, confirmation, *p)
            )
            if await self.wait(lambda: any(a.command == command for a in self.acks), timeout_s):
                return int(next(a.result for a in self.acks if a.command == command))
        return None

    async def fresh_outputs(self, timeout_s: float = 2.0) -> list[int]:
        """SERVO_OUTPUT_RAW servo1..16 sent after now (requested; else the next streamed)."""
        seq = self.servo_raw_seq
        self.link.send(  # the message is the answer: its COMMAND_ACK is not waited for
            mavlink.MAVLink_command_long_message(
                *self.target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                float(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW), 0, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip
        if not await self.wait(lambda: self.servo_raw_seq > seq, timeout_s):
            raise CannotRun("no SERVO_OUTPUT_RAW from the flight controller")
        m = self.servo_raw
        return [int(getattr(m, f"servo{i}_raw", 0)) for i in range(1, 17)]


def _result_name(result: int | None) -> str:
    return "no ack" if result is None else _RESULT_NAMES.get(result, str(result))


async def check(
    cfg: config_mod.ServiceConfig, bench: bool, angle_rad: float, timeout_s: float
) -> Report:
    """Run the check against the flight controller of ``cfg.link``; see the module doc."""
    out = cfg.output
    if out.form != "servo":
        raise CannotRun(
            f"output.form is {out.form!r}: fin-check drives the fin with DO_SET_SERVO "
            "(output.form: servo) only"
        )
    s = _Session(cfg)
    await s.link.open()
    try:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while s.heartbeat is None and loop.time() < deadline:
            s.send_heartbeat()
            await s.wait(lambda: s.heartbeat is not None, 1.0)
        if s.heartbeat is None:
            raise CannotRun(
                f"no HEARTBEAT from the flight controller {s.target[0]}/{s.target[1]} on "
                f"{cfg.link.connect} within {timeout_s:g} s"
            )
        armed = bool(s.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed and not bench:
            raise CannotRun(
                "the vehicle is armed: disarm it, or declare it on the bench with --bench"
            )
        n = out.servo
        values = await s.params.read(servo_param_names(n))
        fc = servo_params(values, n, s.params.refused)
        mismatches = servo_mismatches(fc, out.pwm, "servo")
        if fc.refused:  # the output's mapping is unknown: no motion
            report = Report(n, fc, mismatches, [], list(s.texts))
            _judge(report, [], armed)
            return report
        baseline = await s.fresh_outputs()
        steps = [
            Step("nose-down", out.pwm.angle_to_pwm(angle_rad)),
            Step("nose-up", out.pwm.angle_to_pwm(-angle_rad)),
        ]
        done: list[Step] = []
        for step in steps:
            step.result = await s.command(mavlink.MAV_CMD_DO_SET_SERVO, n, step.pwm_us)
            done.append(step)
            if step.result is None:  # no answer at all: nothing more to learn
                break
            if step.result == mavlink.MAV_RESULT_ACCEPTED:
                await s.wait(lambda st=step: _seen(s, n, st.pwm_us), 1.0)  # type: ignore[misc]
            step.outputs = await s.fresh_outputs()
        trim = Step("back to trim", out.pwm.trim_us)
        if done[-1].result is None:  # sent, not waited for: it would not be acked either
            s.link.send(
                mavlink.MAVLink_command_long_message(
                    *s.target, mavlink.MAV_CMD_DO_SET_SERVO, 0, n, trim.pwm_us, 0, 0, 0, 0, 0
                )
            )
        else:
            trim.result = await s.command(mavlink.MAV_CMD_DO_SET_SERVO, n, trim.pwm_us)
        report = Report(n, fc, mismatches, [*done, trim], list(s.texts))
        _judge(report, baseline, armed)
        return report
    finally:
        s.link.close()


def _seen(s: _Session, servo: int, pwm_us: int) -> bool:
    m = s.servo_raw
    return m is not None and abs(getattr(m, f"servo{servo}_raw", 0) - pwm_us) <= PWM_TOLERANCE_US


def _judge(r: Report, baseline: list[int], armed: bool) -> None:
    n = r.servo
    if r.fc.refused:
        r.verdict = "bad parameter"
        r.detail = [*r.fc.refused, "no fin motion commanded: the output's mapping is unknown"]
        return
    moves = [st for st in r.steps if st.label != "back to trim"]
    silent = [st for st in moves if st.result is None]
    if silent:
        r.verdict = "no answer"
        r.detail.append(
            f"DO_SET_SERVO {n} {silent[0].pwm_us}: no COMMAND_ACK to two tries; the flight "
            "controller answers nothing about its outputs"
        )
        return
    refused = [st for st in moves if st.result != mavlink.MAV_RESULT_ACCEPTED]
    if refused:
        st = refused[0]
        r.verdict = "servo function in use"
        r.detail.append(
            f"DO_SET_SERVO {n} {st.pwm_us} was refused ({_result_name(st.result)}); "
            f"SERVO{n}_FUNCTION = {r.fc.function} (0 lets DO_SET_SERVO drive it)"
        )
        r.detail += [f"flight controller says: {t}" for t in dict.fromkeys(r.texts)]
        return
    missed = [st for st in moves if abs(st.outputs[n - 1] - st.pwm_us) > PWM_TOLERANCE_US]
    trim_us = r.fc.trim_us if r.fc.trim_us is not None else 1500

    def mirrored(st: Step) -> bool:
        return abs(st.outputs[n - 1] - (2 * trim_us - st.pwm_us)) <= PWM_TOLERANCE_US

    if missed and all(mirrored(st) for st in moves):
        r.verdict = "reversed"
        r.detail = [
            f"{st.label}: DO_SET_SERVO {n} {st.pwm_us} us, servo {n} output "
            f"{st.outputs[n - 1]} us: mirrored about trim {trim_us} us"
            for st in moves
        ]
        r.detail += [m for m in r.mismatches if "_REVERSED" in m]
        r.detail.append("the fin would move the opposite way: a climb command dives")
        return
    if missed:
        r.verdict = "wrong channel"
        for st in missed:
            moved = [
                i + 1
                for i, (a, b) in enumerate(zip(baseline, st.outputs, strict=True))
                if i + 1 != n and abs(b - st.pwm_us) <= PWM_TOLERANCE_US and a != b
            ]
            where = f"output {', '.join(map(str, moved))} did" if moved else "no output did"
            r.detail.append(
                f"{st.label}: servo {n} output stayed at {st.outputs[n - 1]} us, not "
                f"{st.pwm_us} us; {where}"
            )
        return
    if r.fc.reversed is not None and any("_REVERSED" in m for m in r.mismatches):
        r.verdict = "reversed"
        r.detail = [m for m in r.mismatches if "_REVERSED" in m]
        r.detail.append("the fin would move the opposite way: a climb command dives")
        return
    if r.mismatches:
        r.verdict = "mapping mismatch"
        r.detail = list(r.mismatches)
        return
    r.verdict = "mapping consistent"
    if armed:
        r.detail.append("checked armed, on the bench (--bench)")


def format_report(r: Report, cfg: config_mod.ServiceConfig, armed_text: str = "") -> str:
    """The printed report (one verdict line at the end)."""
    p = cfg.output.pwm
    fc = r.fc

    def v(x: object) -> str:
        return "?" if x is None else str(int(x) if isinstance(x, bool) else x)

    lines = [
        f"fin-check: flight controller {cfg.link.vehicle_system}/{cfg.link.vehicle_component} "
        f"on {cfg.link.connect}{armed_text}",
        f"config: output.servo {r.servo}, PWM min {p.min_us} trim {p.trim_us} max {p.max_us} "
        f"reversed {str(p.reversed).lower()}, limit {math.degrees(p.limit_rad):g} deg",
        f"flight controller: SERVO{r.servo}_FUNCTION {v(fc.function)} MIN {v(fc.min_us)} "
        f"MAX {v(fc.max_us)} TRIM {v(fc.trim_us)} REVERSED {v(fc.reversed)}",
    ]
    for st in r.steps:
        seen = f"; SERVO_OUTPUT_RAW servo{r.servo} {st.outputs[r.servo - 1]}" if st.outputs else ""
        lines.append(
            f"{st.label}: DO_SET_SERVO {r.servo} {st.pwm_us} -> {_result_name(st.result)}{seen}"
        )
    lines += [f"  {d}" for d in r.detail]
    lines.append(f"verdict: {r.verdict}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """``autopilot fin-check``: the exit status (0 only for a consistent mapping)."""
    try:
        cfg = config_mod.load(args.config)
    except ConfigError as exc:
        print(
            f"autopilot fin-check: {len(exc.problems)} configuration problem(s):", file=sys.stderr
        )
        for problem in exc.problems:
            print(f"  {problem}", file=sys.stderr)
        return EXIT_CANNOT_RUN
    if args.connect:
        import dataclasses

        cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, connect=args.connect))
    if not (
        math.isfinite(args.angle_deg)
        and 0.5 <= args.angle_deg <= math.degrees(cfg.control.law.elevator_limit_rad)
    ):
        print(
            f"autopilot fin-check: --angle-deg {args.angle_deg:g} must be between 0.5 and "
            f"the fin limit {math.degrees(cfg.control.law.elevator_limit_rad):g} "
            "(control.law.elevator_limit_rad)",
            file=sys.stderr,
        )
        return EXIT_CANNOT_RUN
    t0 = time.monotonic()
    try:
        report = asyncio.run(check(cfg, args.bench, math.radians(args.angle_deg), args.timeout))
    except CannotRun as exc:
        print(f"autopilot fin-check: {exc}", file=sys.stderr)
        return EXIT_CANNOT_RUN
    except (OSError, ValueError) as exc:
        print(f"autopilot fin-check: cannot open {cfg.link.connect}: {exc}", file=sys.stderr)
        return EXIT_CANNOT_RUN
    text = format_report(report, cfg)
    print(text + f"\n({time.monotonic() - t0:.1f} s)")
    if report.verdict == "no answer":
        return EXIT_CANNOT_RUN
    return EXIT_CONSISTENT if report.verdict == "mapping consistent" else EXIT_INCONSISTENT
