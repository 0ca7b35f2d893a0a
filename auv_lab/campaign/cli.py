"""``auv-campaign CAMPAIGN.yaml``: run a Monte Carlo or a sweep on Dask and write its report.

Exit codes: 0 done, 1 the campaign could not run (cluster, output directory), 2 the
campaign file is wrong (every problem listed, one per line).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from auv_common.settings import ConfigError
from auv_common.shipped import resolve
from auv_lab.campaign.case import MODES
from auv_lab.campaign.config import load_campaign, with_overrides
from auv_lab.campaign.run import CampaignError, run_campaign


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is below the minimum 1")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="auv-campaign", description=__doc__.split("\n")[0])
    parser.add_argument(
        "campaign", type=Path, help="campaign YAML, or a shipped campaign's name (monte-carlo)"
    )
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--cases", type=_positive, default=None, help="number of cases")
    parser.add_argument("--seed", type=int, default=None, help="campaign seed")
    parser.add_argument(
        "--scheduler", default=None, help="existing Dask scheduler, e.g. tcp://10.0.0.5:8786"
    )
    parser.add_argument(
        "--workers", type=_positive, default=None, help="local worker processes (default: cores)"
    )
    parser.add_argument("--mode", choices=MODES, default="inprocess")
    parser.add_argument("--resume", action="store_true", help="run only the cases not in --out")
    args = parser.parse_args(argv)
    try:
        path = resolve(args.campaign, "campaigns")  # a path or a shipped name
        campaign = with_overrides(load_campaign(path), cases=args.cases, seed=args.seed)
    except ConfigError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / "campaigns" / campaign.name
    where = args.scheduler or f"a local cluster of {args.workers or 'one worker per core'}"
    print(
        f"campaign {campaign.name}: {campaign.cases} cases x {', '.join(campaign.controllers)} "
        f"({args.mode}) on {where} -> {out}"
    )
    try:
        outcome = run_campaign(
            campaign,
            out,
            mode=args.mode,
            scheduler=args.scheduler,
            workers=args.workers,
            resume=args.resume,
        )
    except CampaignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"ran {outcome.ran} cases ({outcome.skipped} already done) in {outcome.wall_s:.1f} s")
    for name, s in outcome.summary["controllers"].items():
        lo, hi = s["wilson95"] or (float("nan"), float("nan"))
        share = s["share"] if s["share"] is not None else float("nan")
        print(
            f"  {name:<5} {s['passed']:>5}/{s['cases']:<5} {100 * share:5.1f} % "
            f"(95 % {100 * lo:.1f}-{100 * hi:.1f}), errors {s['errors']}, "
            f"authority lost (false alarms) {s['authority_lost']}; "
            f"{s['passed_of_attainable']}/{s['cases'] - s['unattainable']} of the plants "
            "that can settle in time at the pitch limit; "
            f"{s['passed_coupled']}/{s['coupled']} of those with a heave coupling ratio >= 1"
        )
    print(f"report: {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
