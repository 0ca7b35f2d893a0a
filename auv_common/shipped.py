"""The shipped default files (service config, vehicles, scenarios, campaigns) by name.

The repository keeps them in its top-level ``config/`` folder; ``auv_common/defaults`` is
a symbolic link to it, declared as package data, so the same files are found in a source
checkout, an editable install and an installed wheel (where setuptools copied them into
``site-packages/auv_common/defaults/``). Every default path of the console scripts comes
from :func:`shipped`, so they work from any folder; :func:`resolve` lets a command take a
shipped scenario, vehicle or campaign by its name (``paper``) as well as a path.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from auv_common.settings import ConfigError, Problem

KINDS = ("scenarios", "vehicles", "campaigns")


def _root() -> Path:
    return Path(str(files("auv_common") / "defaults"))


def shipped(name: str) -> Path:
    """The path of the shipped file ``name`` (e.g. ``"vehicles/remus100.yaml"``).

    Raises FileNotFoundError naming the file and listing what is shipped.
    """
    root = _root()
    path = root / name
    if not path.is_file():
        raise FileNotFoundError(
            f"{name}: no such shipped default (shipped: {', '.join(shipped_names())})"
        )
    return path


def shipped_names() -> list[str]:
    """Every shipped file, as the names :func:`shipped` takes, sorted."""
    root = _root()
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*.yaml"))


def names_of(kind: str) -> list[str]:
    """The shipped files of ``kind`` (``scenarios``, ``vehicles``, ``campaigns``) by name."""
    root = _root() / kind
    return sorted(p.stem for p in root.glob("*.yaml"))


def resolve(arg: str | Path, kind: str) -> Path:
    """The file ``arg`` names: a path when it is one, else the shipped ``kind`` of that
    name (``paper`` or ``paper.yaml`` -> ``scenarios/paper.yaml``), so a command works from
    any folder. Neither: a ConfigError that lists the shipped names of ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r} is not one of {', '.join(KINDS)}")
    path = Path(arg)
    if path.is_file():
        return path
    name = path.name[: -len(".yaml")] if path.name.endswith(".yaml") else path.name
    if path.parent == Path(".") and name:
        candidate = _root() / kind / f"{name}.yaml"
        if candidate.is_file():
            return candidate
    known = ", ".join(names_of(kind))
    what = kind[:-1]
    raise ConfigError(
        [
            Problem(
                str(arg),
                "<file>",
                f"no such file, and no shipped {what} of that name (shipped {kind}: {known})",
            )
        ]
    )
