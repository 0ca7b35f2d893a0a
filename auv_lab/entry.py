"""Console-script entry points of the lab commands, safe in a vehicle install.

The vehicle installs the package without extras (``pip install auv-depth-autopilot``):
``auv-experiment`` needs the ``report`` extra (matplotlib) and ``auv-campaign`` the
``campaign`` extra (Dask). Each entry point checks that its extra's modules are there
before it imports the command, so without them the command says in one line what to
install and exits 2, before it parses a file or writes anything.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib.util import find_spec

PACKAGE = "auv-depth-autopilot"
EXIT_MISSING_EXTRA = 2
# command -> (extra, the top-level modules it brings)
EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "auv-experiment": ("report", ("matplotlib",)),
    "auv-campaign": ("campaign", ("dask", "distributed", "matplotlib")),
}


def missing_extra(command: str) -> str | None:
    """The one line to print when ``command``'s extra is not installed, else None."""
    extra, modules = EXTRAS[command]
    missing = [m for m in modules if find_spec(m) is None]
    if not missing:
        return None
    return (
        f"{command}: needs the '{extra}' extra (missing {', '.join(missing)}): "
        f"pip install '{PACKAGE}[{extra}]'"
    )


def _guarded(command: str) -> int | None:
    line = missing_extra(command)
    if line is not None:
        print(line, file=sys.stderr)
        return EXIT_MISSING_EXTRA
    return None


def experiment(argv: Sequence[str] | None = None) -> int:
    """``auv-experiment``: :func:`auv_lab.experiment.main` once matplotlib is there."""
    code = _guarded("auv-experiment")
    if code is not None:
        return code
    from auv_lab.experiment import main

    return main(argv)


def campaign(argv: Sequence[str] | None = None) -> int:
    """``auv-campaign``: :func:`auv_lab.campaign.cli.main` once Dask is there."""
    code = _guarded("auv-campaign")
    if code is not None:
        return code
    from auv_lab.campaign.cli import main

    return main(argv)
