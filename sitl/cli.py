"""``auv-sitl``: the simulated REMUS 100 behind a simulated ArduSub, on UDP.

    auv-sitl [--config FILE] [--scenario FILE] [--listen URL] [--out URL]... [--pty-link PATH]
             [--lockstep] [--duration S] [--seed N] [--record FILE]

URLs are pymavlink connection strings (``udpin:HOST:PORT``, ``udpout:HOST:PORT``),
or ``serial:pty``: a pseudo-terminal pair whose device path is printed
(``auv-sitl: serial pty /dev/pts/N``) for the service's ``--connect /dev/pts/N,BAUD``;
``--pty-link PATH`` also names it with a symlink.
The scenario clock starts at the first MAVLink message on ``--listen``. The
program exits by itself when the scenario (or ``--duration``) ends, and on
SIGINT/SIGTERM; in every case with status 0, the record flushed and one final
``auv-sitl stats {...}`` line (JSON) on stdout. A bad config, scenario or URL
exits with status 2 and a message naming the file, the key and the bound; a
listen address already in use exits with status 1 and one line naming it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from auv_common.settings import ConfigError
from auv_common.shipped import resolve
from sitl import ardupilot_json
from sitl.config import DEFAULT_CONFIG_PATH, EndpointConfig, SitlConfig, load_sitl_config
from sitl.endpoint import Endpoint, Options
from sitl.links import Link, LinkInUseError, LinkUrlError, PtyLink, TcpLink, UdpLink, parse_url
from sitl.record import TruthRecorder
from sitl.scenario import MAX_TIME_S, Scenario, load_scenario
from sitl.simulation import Simulation

DEFAULT_LISTEN = "udpin:127.0.0.1:14560"
ARDUPILOT_JSON_PORT = ardupilot_json.DEFAULT_PORT
DEFAULT_HOLD_S = 30.0  # ArduSub 4.7: ground pressure settled by ~15 s, EKF origin set at ~23 s
EXIT_USAGE = 2
EXIT_IN_USE = 1  # a listen address already bound

log = logging.getLogger("sitl.cli")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number of seconds")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The command line (also used by the docs)."""
    p = argparse.ArgumentParser(
        prog="auv-sitl",
        description="REMUS 100 vertical-plane SITL that speaks MAVLink like ArduSub.",
    )
    p.add_argument(
        "--config",
        default=str(DEFAULT_CONFIG_PATH),
        help="vehicle YAML file, or a shipped vehicle's name (remus100)",
    )
    p.add_argument(
        "--scenario",
        help="scenario YAML file, or a shipped scenario's name (paper, hold, ...); "
        "default: no events, runs until stopped",
    )
    p.add_argument("--listen", default=DEFAULT_LISTEN, help=f"main link (default {DEFAULT_LISTEN})")
    p.add_argument(
        "--out",
        action="append",
        default=[],
        metavar="URL",
        help="extra link that mirrors telemetry and accepts commands (repeatable), "
        "e.g. udpout:127.0.0.1:14550 for MAVProxy/QGroundControl",
    )
    p.add_argument(
        "--pty-link",
        metavar="PATH",
        help="with serial:pty, also name the device PATH (a symlink, removed at exit)",
    )
    p.add_argument("--lockstep", action="store_true", help="lockstep frames (design §6.4)")
    p.add_argument("--duration", type=_positive_seconds, metavar="S", help="stop after S sim s")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    p.add_argument("--record", metavar="FILE", help="ground truth per physics step, JSON Lines")
    p.add_argument(
        "--ardupilot-json",
        nargs="?",
        const=str(ARDUPILOT_JSON_PORT),
        metavar="[HOST:]PORT",
        help="serve ArduPilot's JSON physics interface instead of MAVLink: the physics of "
        f"an ArduSub SITL run with --model JSON (default port {ARDUPILOT_JSON_PORT})",
    )
    p.add_argument(
        "--servo",
        type=int,
        default=9,
        choices=range(1, 33),
        metavar="N",
        help="--ardupilot-json: the firmware's output driving the stern plane (default 9)",
    )
    p.add_argument(
        "--hold",
        type=_positive_seconds,
        default=DEFAULT_HOLD_S,
        metavar="S",
        help="--ardupilot-json: physics seconds at the surface before the dive, while the "
        f"firmware calibrates (default {DEFAULT_HOLD_S:g}; SIGUSR1 starts it at once)",
    )
    p.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="stderr log level (default INFO)",
    )
    return p


def _open_link(text: str, primary: bool, args: argparse.Namespace, cfg: EndpointConfig) -> Link:
    url = parse_url(text)
    if url.mode == "pty":
        link = PtyLink(url, primary, cfg.sysid, cfg.compid, args.pty_link, cfg.max_datagram_bytes)
        args.pty_link = None  # the symlink names the first pty only
        where = f" (link {link.symlink})" if link.symlink else ""
        print(f"auv-sitl: serial pty {link.device}{where}", flush=True)
        return link
    if url.mode == "tcp":
        return TcpLink(url, primary, cfg.sysid, cfg.compid, cfg.max_datagram_bytes)
    return UdpLink(url, cfg.max_peers, primary=primary, max_datagram_bytes=cfg.max_datagram_bytes)


def _open_links(args: argparse.Namespace, cfg: EndpointConfig) -> tuple[Link, list[Link]]:
    listen = _open_link(args.listen, True, args, cfg)
    outs: list[Link] = []
    try:
        for url in args.out:
            outs.append(_open_link(url, False, args, cfg))
    except (LinkUrlError, LinkInUseError):
        listen.close()
        for link in outs:
            link.close()
        raise
    return listen, outs


def main(argv: Sequence[str] | None = None) -> int:
    """Run the SITL; returns the process exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s auv-sitl %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        cfg = load_sitl_config(resolve(args.config, "vehicles"))
        if args.scenario:
            scenario = load_scenario(resolve(args.scenario, "scenarios"))
        else:
            scenario = Scenario(name="free", duration_s=MAX_TIME_S)
    except ConfigError as exc:
        print(f"auv-sitl: configuration error:\n{exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.ardupilot_json is not None:
        return _run_ardupilot_json(args, cfg, scenario)
    try:
        listen, outs = _open_links(args, cfg.mavlink)
    except LinkUrlError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except LinkInUseError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return EXIT_IN_USE

    try:
        recorder = TruthRecorder(args.record) if args.record else None
    except OSError as exc:
        print(f"auv-sitl: --record {args.record}: {exc.strerror}", file=sys.stderr)
        for link in (listen, *outs):
            link.close()
        return EXIT_USAGE
    sim = Simulation(cfg.plant, cfg.sensors, scenario, seed=args.seed)
    options = Options(lockstep=args.lockstep, duration_s=args.duration, record=recorder)
    endpoint = Endpoint(cfg, sim, listen, outs, options)

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %s: stopping", signal.Signals(signum).name)
        endpoint.request_stop()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    log.info(
        "scenario %r (%g s), %s mode, listening on %s%s; waiting for the first message",
        scenario.name,
        scenario.duration_s,
        "lockstep" if args.lockstep else "real-time",
        args.listen,
        "".join(f", out {u}" for u in args.out),
    )
    stats: dict[str, int] = {}
    try:
        stats = endpoint.run()
    finally:
        endpoint.close()
        if recorder is not None:
            recorder.close(stats or endpoint.final_stats())
    print("auv-sitl stats " + json.dumps(stats), flush=True)
    return 0


def _run_ardupilot_json(args: argparse.Namespace, cfg: SitlConfig, scenario: Scenario) -> int:
    """``--ardupilot-json``: the physics of an ArduPilot SITL (sitl/ardupilot_json.py)."""
    try:
        ardupilot_json.parse_address(args.ardupilot_json)
        recorder = TruthRecorder(args.record) if args.record else None
    except ValueError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"auv-sitl: --record {args.record}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE

    def on_server(server: ardupilot_json.JsonServer) -> None:
        def stop(signum: int, _frame: FrameType | None) -> None:
            log.info("signal %s: stopping", signal.Signals(signum).name)
            server.request_stop()

        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGUSR1, lambda *_: server.physics.start_dive())

    stats: dict[str, int] = {}
    try:
        stats = ardupilot_json.serve(
            cfg, scenario, args.ardupilot_json, seed=args.seed, servo=args.servo,
            hold_s=args.hold, duration_s=args.duration, record=recorder, on_server=on_server,
        )  # fmt: skip
    except ValueError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"auv-sitl: cannot listen on {args.ardupilot_json}: {exc.strerror}", file=sys.stderr)
        return EXIT_IN_USE
    finally:
        if recorder is not None:
            recorder.close(stats or None)
    print("auv-sitl stats " + json.dumps(stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
