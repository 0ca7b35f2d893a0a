"""Benchmark scripts. Each module exposes ``run(quick: bool = False) -> list[Row]`` and runs
as a script; ``python -m bench`` runs them all and prints one table."""

from __future__ import annotations

from typing import NamedTuple


class Row(NamedTuple):
    """One printed figure: what, value, unit, and the target it is judged against ('' if none)."""

    name: str
    value: float
    unit: str
    target: str = ""
