"""``autopilot``: the onboard depth autopilot service (also ``python -m autopilot.cli``).

    autopilot run [--config FILE] [--connect URL] [--clock wall|vehicle] [--record FILE]
                  [--tlog FILE] [--log-level LEVEL]
    autopilot check-config FILE
    autopilot params [--config FILE]
    autopilot default-config [--path]
    autopilot fin-check [--config FILE] [--connect URL] [--bench] [--angle-deg DEG]
    autopilot identify --out OUT.yaml [--config IN.yaml] [--connect URL] [--clock wall|vehicle]
                       [--depth-m D] [--speeds U ...] (docs/identify.md)

``run`` and ``check-config`` exit 1 on a bad config (every problem listed with file, key
and bound) or an unusable signing key file; ``run`` exits 0 after SIGTERM/SIGINT once the
elevator is safe and the record flushed. ``params`` prints the MAVLink parameter table as
Markdown; ``default-config`` the shipped ``autopilot.yaml`` (``--path``: where; docs/usage.md).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import os
import signal
import sys
from collections.abc import Callable, Sequence

from autopilot import config as config_mod
from autopilot import logs
from auv_common.settings import ConfigError

EXIT_OK, EXIT_BAD = 0, 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autopilot", description="Onboard AUV depth autopilot.")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the service")
    run.add_argument("--config", help="service YAML (default: built-in defaults)")
    run.add_argument("--connect", help="MAVLink connection string (overrides link.connect)")
    run.add_argument("--clock", choices=("wall", "vehicle"), help="overrides clock")
    run.add_argument("--record", help="flight record JSON Lines file (overrides record.path)")
    run.add_argument("--tlog", help=".tlog of all MAVLink traffic (overrides record.tlog)")
    run.add_argument(
        "--log-level", choices=("debug", "info", "warning", "error"), help="overrides log_level"
    )
    chk = sub.add_parser("check-config", help="validate a config file (exit 0/1)")
    chk.add_argument("file")
    par = sub.add_parser("params", help="print the MAVLink parameter table (Markdown)")
    par.add_argument("--config")
    dfl = sub.add_parser("default-config", help="print the shipped, commented autopilot.yaml")
    dfl.add_argument("--path", action="store_true", help="print where it is installed instead")
    fin = sub.add_parser("fin-check", help="check the fin's output, sign and mapping (exit 0/1/2)")
    from autopilot.fincheck import add_arguments

    add_arguments(fin)
    ident = sub.add_parser(
        "identify", help="fly an identification manoeuvre and write the identified config"
    )
    from autopilot.identify.command import add_arguments as identify_arguments

    identify_arguments(ident)
    return p


def _print_problems(exc: ConfigError) -> None:
    print(f"autopilot: {len(exc.problems)} configuration problem(s):", file=sys.stderr)
    for problem in exc.problems:
        print(f"  {problem}", file=sys.stderr)


def _with_overrides(cfg: config_mod.ServiceConfig, args: argparse.Namespace) -> object:
    link, record = cfg.link, cfg.record
    if args.connect:
        link = dataclasses.replace(link, connect=args.connect)
    if args.record:
        record = dataclasses.replace(record, path=args.record)
    if args.tlog:
        record = dataclasses.replace(record, tlog=args.tlog)
    changes: dict[str, object] = {"link": link, "record": record}
    if args.clock:
        changes["clock"] = args.clock
    if args.log_level:
        changes["log_level"] = args.log_level
    return dataclasses.replace(cfg, **changes)  # type: ignore[arg-type]


def _run(args: argparse.Namespace) -> int:
    from autopilot.service import Service
    from autopilot.service import run as run_loop
    from auv_common.wire import parse_url

    try:
        cfg = config_mod.load(args.config)
        cfg = _with_overrides(cfg, args)  # type: ignore[assignment]
        parse_url(cfg.link.connect, cfg.link.baud)  # type: ignore[attr-defined]
        problems = config_mod.check(cfg, "command line")  # type: ignore[arg-type]
        if problems:  # an override (--connect, --clock) can break a cross-field rule
            raise ConfigError(problems)
    except ConfigError as exc:
        _print_problems(exc)
        return EXIT_BAD
    except ValueError as exc:
        print(f"autopilot: {exc}", file=sys.stderr)
        return EXIT_BAD
    assert isinstance(cfg, config_mod.ServiceConfig)
    if cfg.link.signing_key_file:  # refuse before anything starts (mode, format, missing)
        from autopilot.signing import open_signing_key

        try:
            open_signing_key(cfg.link.signing_key_file)
        except (OSError, ValueError) as exc:
            print(f"autopilot: {exc}", file=sys.stderr)
            return EXIT_BAD
    logs.configure(cfg.log_level)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        service = Service(cfg)
        return await service.run(stop)

    try:
        return run_loop(main())  # asyncio.run on a select() loop (microsecond timers)
    except OSError as exc:
        logs.get("cli").error("cannot start", error=str(exc))
        return EXIT_BAD


def _check(args: argparse.Namespace) -> int:
    try:
        cfg = config_mod.load(args.file)
    except ConfigError as exc:
        _print_problems(exc)
        return EXIT_BAD
    if cfg.link.signing_key_file:  # what `run` would refuse (ExecStartPre shows it)
        from autopilot.signing import open_signing_key

        try:
            open_signing_key(cfg.link.signing_key_file)
        except (OSError, ValueError) as exc:
            print(f"autopilot: {args.file}: link.signing_key_file: {exc}", file=sys.stderr)
            return EXIT_BAD
    print(f"{args.file}: OK")
    return EXIT_OK


def _params(args: argparse.Namespace) -> int:
    from autopilot.gcs import build_params

    try:
        cfg = config_mod.load(args.config)
    except ConfigError as exc:
        _print_problems(exc)
        return EXIT_BAD
    print("| MAVLink name | key | unit | min | max | doc |")
    print("|---|---|---|---|---|---|")
    for d in build_params(cfg):
        if d.choices:
            lo, hi = "0", str(len(d.choices) - 1)
            doc = ", ".join(f"{i} {c}" for i, c in enumerate(d.choices))
        else:
            lo = "" if d.lo is None else f"{d.lo:g}"
            hi = "" if d.hi is None else f"{d.hi:g}"
            doc = d.doc + (f" (item {d.index + 1})" if d.index is not None else "")
            if d.kind is bool:
                lo, hi = "0", "1"
        print(f"| `{d.name}` | `{d.key}` | {d.unit} | {lo} | {hi} | {doc} |")
    return EXIT_OK


def _default_config(args: argparse.Namespace) -> int:
    from auv_common.shipped import shipped

    path = shipped("autopilot.yaml")
    print(path if args.path else path.read_text(encoding="utf-8"), end="\n" if args.path else "")
    return EXIT_OK


def _quiet_on_closed_stdout(command: Callable[[argparse.Namespace], int]) -> Callable[..., int]:
    """``command`` whose output may go to a reader that stops early (``| head``): no traceback.

    Once the pipe is closed, stdout is pointed at /dev/null so the interpreter's final
    flush cannot fail either; the reader chose to stop, so the exit status stays 0.
    """

    def wrapped(args: argparse.Namespace) -> int:
        try:
            code = command(args)
            sys.stdout.flush()
        except BrokenPipeError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
            return EXIT_OK
        return code

    return wrapped


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``autopilot`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "fin-check":
        from autopilot.fincheck import main as fin_check

        return fin_check(args)
    if args.command == "identify":
        from autopilot.identify.command import main as identify

        return identify(args)
    if args.command == "check-config":
        return _quiet_on_closed_stdout(_check)(args)
    if args.command == "default-config":
        return _quiet_on_closed_stdout(_default_config)(args)
    return _quiet_on_closed_stdout(_params)(args)


if __name__ == "__main__":
    sys.exit(main())
