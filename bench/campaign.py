"""Campaign throughput: cases per second in-process on 1 and 2 Dask workers, and seconds per
case over MAVLink.

The shipped Monte Carlo (three ~50 s closed-loop runs a case) on two
``distributed.LocalCluster``s of single-threaded workers, as ``auv-campaign`` makes them,
started and warmed before the clock starts, so the figure is the steady throughput of
``auv_lab.campaign.case.run_case``. Batches of 40 cases alternate between 1 and 2 workers;
the speed-up is the median of the adjacent pairs' ratios, so a burst of other load hits
both sides of a pair (target >= 1.8x on 2 cores). The worker CPU seconds per case on 1 and
on 2 workers tell a low speed-up's causes apart: equal figures mean no extra work per case,
the gap is other load. MAVLink: the same cases serially as the real two processes.
Figures are printed, never asserted.

Run: ``python bench/campaign.py [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_lab.campaign.case import run_case
from auv_lab.campaign.config import Campaign, load_campaign
from auv_lab.campaign.run import dask_client
from bench import Row

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "config" / "campaigns" / "monte-carlo.yaml"


def _warm() -> bool:
    import auv_lab.campaign.case  # noqa: F401 - imported so the first task is not timed cold

    return True


def _cpu_s(client: Any) -> float:
    """CPU seconds used so far by all the cluster's worker processes."""
    return sum(client.run(time.process_time).values())


def _batch_rate(client: Any, shared: Any, first: int, cases: int) -> tuple[float, float]:
    """(cases per second, worker CPU seconds per case) of one batch on ``client``'s cluster."""
    from distributed import wait

    cpu0 = _cpu_s(client)
    t0 = time.perf_counter()
    futures = [client.submit(run_case, shared, first + i, pure=False) for i in range(cases)]
    wait(futures)
    wall = time.perf_counter() - t0
    if any(f.status != "finished" for f in futures):
        raise RuntimeError("a benchmark case failed")
    return cases / wall, (_cpu_s(client) - cpu0) / cases


def scaling(
    campaign: Campaign, batch: int, pairs: int
) -> tuple[tuple[list[float], list[float]], tuple[list[float], list[float]]]:
    """Rates (cases/s) and worker CPU s per case of alternating batches on a 1-worker and a
    2-worker LocalCluster."""
    rates: tuple[list[float], list[float]] = ([], [])
    cpu: tuple[list[float], list[float]] = ([], [])
    with dask_client(None, 1) as one, dask_client(None, 2) as two:
        shared = []
        for client, n in ((one, 1), (two, 2)):
            client.wait_for_workers(n, timeout=60)
            client.run(_warm)
            shared.append(client.scatter(campaign, broadcast=True))
        for k in range(pairs):
            for side, client in enumerate((one, two)):
                rate, cpu_per_case = _batch_rate(client, shared[side], k * batch, batch)
                rates[side].append(rate)
                cpu[side].append(cpu_per_case)
            print(
                f"  pair {k + 1}: 1 worker {rates[0][-1]:.2f}, 2 workers {rates[1][-1]:.2f} "
                f"cases/s ({batch} cases each)",
                file=sys.stderr,
            )
    return rates, cpu


def mavlink_s_per_case(campaign: Campaign, cases: int) -> float:
    """Wall seconds per case (all its controllers) over MAVLink, serially in this process."""
    t0 = time.perf_counter()
    for i in range(cases):
        rows = run_case(campaign, i, mode="mavlink")
        errors = [r["error"] for r in rows if r["error"]]
        if errors:
            raise RuntimeError(f"MAVLink case {i} failed: {errors[0]}")
    return (time.perf_counter() - t0) / cases


def run(quick: bool = False) -> list[Row]:
    campaign = load_campaign(CAMPAIGN)
    batch, pairs = (8, 3) if quick else (40, 5)
    (one, two), (cpu_one, cpu_two) = scaling(campaign, batch, pairs)
    ratios = [b / a for a, b in zip(one, two, strict=True)]
    speedup = statistics.median(ratios)
    per_run = len(campaign.controllers)
    mav = mavlink_s_per_case(campaign, 1 if quick else 2)
    one_rate = statistics.median(one)
    return [
        Row("in-process, 1 worker", one_rate, "cases/s", f"median of {pairs}; {per_run} runs/case"),
        Row("in-process, 2 workers", statistics.median(two), "cases/s", f"median of {pairs}"),
        Row("speed-up 1 -> 2 workers", speedup, "x", ">= 1.8 (median of pair ratios)"),
        Row("scaling efficiency", speedup / 2, "1"),
        Row("speed-up, best pair", max(ratios), "x"),
        Row("worker CPU per case, 1 worker", statistics.median(cpu_one), "s"),
        Row(
            "worker CPU per case, 2 workers", statistics.median(cpu_two), "s", "same = no overhead"
        ),
        Row("MAVLink lockstep", mav, "s/case", f"{per_run} runs/case, serial"),
        Row("MAVLink vs in-process (1 w)", mav * one_rate, "x slower"),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    for r in run(args.quick):
        print(f"{r.name:<30} {r.value:>10.3f} {r.unit:<8} {r.target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
