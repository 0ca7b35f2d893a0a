"""Run every benchmark of the project and print one table, with the machine it ran on.

Usage: ``python -m bench [--quick] [--only NAME ...]``. Each benchmark module
exposes ``run(quick) -> list[Row]``; figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys
import time
import traceback

from bench import Row

MODULES = (
    "sitl_physics",
    "sitl_lockstep",
    "control_step",
    "service_tick",
    "frame_feed",
    "lockstep_vs_minimal",
    "tick_stages",
    "campaign",
)


def machine() -> str:
    """One line naming the machine: CPU model, cores, Python, OS."""
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{cpu}; {os.cpu_count()} cores; load {load:.2f}; Python {platform.python_version()}; "
        f"{platform.system()} {platform.release()}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="short runs (smoke check)")
    parser.add_argument("--only", nargs="*", choices=MODULES, help="run only these")
    args = parser.parse_args(argv)
    names = args.only or list(MODULES)
    print(f"machine: {machine()}")
    rows: list[tuple[str, Row]] = []
    failed: list[str] = []
    for name in names:
        t0 = time.perf_counter()
        try:
            module = importlib.import_module(f"bench.{name}")
            got = module.run(quick=args.quick)
        except Exception:  # report and go on: one broken benchmark must not hide the others
            traceback.print_exc()
            failed.append(name)
            continue
        rows.extend((name, r) for r in got)
        print(f"[{name}: {time.perf_counter() - t0:.1f} s]", file=sys.stderr)
    width = max((len(r.name) for _, r in rows), default=10)
    print(f"\n{'benchmark':<14} {'figure':<{width}} {'value':>12} {'unit':<8} target")
    for bench_name, r in rows:
        print(f"{bench_name:<14} {r.name:<{width}} {r.value:>12.4g} {r.unit:<8} {r.target}")
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
