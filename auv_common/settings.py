"""Declared parameters: each setting is declared once, with default, bounds, unit and doc.

Every configurable object in the project (service, control core, SITL vehicle,
scenarios) is a frozen dataclass whose fields are declared with :func:`param`
(a value) or :func:`section` (a nested dataclass). :func:`build` turns a parsed
YAML mapping into that object and collects *every* problem it finds (unknown
key, wrong type, value out of bounds) into one :class:`ConfigError`, each
naming the file, the dotted key and the bound, so a user fixes a broken file in
one pass instead of one error at a time (as LSTS DUNE declares its parameters).

Units are part of the names (``depth_m``, ``pitch_rad``). A field ending in
``_rad`` (or ``_radps``) may be given in YAML with the ``_deg`` (``_degps``)
suffix instead; it is converted at load, and a bound is reported in the unit
the user wrote.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

# Suffix a user may write instead of the stored one, and the factor to the stored unit.
_ALT_UNITS: dict[str, tuple[str, float]] = {
    "_rad": ("_deg", math.pi / 180.0),
    "_radps": ("_degps", math.pi / 180.0),
}


def param(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    doc: str = "",
    choices: tuple[str, ...] | None = None,
    live: bool = False,
    mavlink: str | tuple[str, ...] | None = None,
) -> Any:
    """Declare a scalar (or tuple) setting with its default, inclusive bounds, unit and doc.

    ``live``: it may be changed while running (the service publishes it as a MAVLink
    parameter and applies a PARAM_SET); otherwise a change needs a restart.
    ``mavlink``: its MAVLink parameter name within its section (the sections' ``mavlink``
    prefixes go in front, joined by ``_``, as ArduPilot's var_info groups do): a name for
    a scalar; for a tuple either one name per element or a pattern with ``{n}`` (the
    element number from 1). Every live setting needs one: a ground station's saved
    parameter file refers to these names, so they stay put when a field is renamed."""
    meta = {
        "lo": lo, "hi": hi, "unit": unit, "doc": doc, "choices": choices, "live": live,
        "mavlink": mavlink,
    }  # fmt: skip
    if isinstance(default, list):
        raise TypeError("use a tuple default for sequence parameters (dataclasses are frozen)")
    return dataclasses.field(default=default, metadata=meta)


def section(cls: type[T], doc: str = "", live: bool = False, mavlink: str = "") -> Any:
    """Declare a nested settings object whose defaults are its own declared defaults
    (``live``: every setting in it is live, see :func:`param`; ``mavlink``: the prefix of
    its settings' MAVLink names, so one class can serve two sections, e.g. two observers)."""
    meta = {"doc": doc, "section": True, "live": live, "mavlink": mavlink}
    return dataclasses.field(default_factory=cls, metadata=meta)


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a configuration: where it is, which key, and what bound it broke."""

    source: str
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.source}: {self.key}: {self.message}"


class ConfigError(ValueError):
    """A configuration was rejected; ``problems`` lists every reason, not just the first."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


@dataclass(frozen=True)
class ParamInfo:
    """Flat description of one declared parameter (for docs, parameter tables, GCS)."""

    key: str
    default: Any
    lo: float | None
    hi: float | None
    unit: str
    doc: str
    choices: tuple[str, ...] | None
    kind: type
    live: bool = False  # changeable while running (declared with live=True, or its section)
    # MAVLink name with its sections' prefixes: a name, a tuple of names (one per element)
    # or a pattern with "{n}" (tuple element number from 1); None when not declared.
    mavlink: str | tuple[str, ...] | None = None

    def mavlink_names(self, count: int = 1) -> tuple[str, ...]:
        """The MAVLink names of this setting's ``count`` elements (1 for a scalar), or a
        ValueError naming the key when it declares none or too few."""
        names = self.mavlink
        if names is None:
            raise ValueError(f"{self.key}: no MAVLink name declared (param(..., mavlink=...))")
        if isinstance(names, tuple):
            if len(names) < count:
                msg = f"{self.key}: {count} elements but {len(names)} MAVLink names declared"
                raise ValueError(msg)
            return names[:count]
        if "{n}" in names:
            return tuple(names.format(n=i + 1) for i in range(count))
        if count != 1:
            raise ValueError(f"{self.key}: a tuple needs names or a pattern with {{n}}")
        return (names,)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _fmt_bound(value: float, factor: float) -> str:
    return f"{value / factor:g}"


def _check_scalar(
    value: Any, tp: Any, meta: Mapping[str, Any], factor: float
) -> tuple[Any, str | None]:
    """Coerce one value to ``tp`` and check bounds; returns (value, problem or None)."""
    if tp is bool:
        if not isinstance(value, bool):
            return value, f"expected true/false, got {value!r}"
        return value, None
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return value, f"expected an integer, got {value!r}"
        out: Any = value
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"expected a number, got {value!r}"
        out = float(value) * factor
        if not math.isfinite(out):
            return value, f"expected a finite number, got {value!r}"
    elif tp is str:
        if not isinstance(value, str):
            return value, f"expected a string, got {value!r}"
        choices = meta.get("choices")
        if choices and value not in choices:
            return value, f"{value!r} is not one of {', '.join(choices)}"
        return value, None
    else:
        return value, f"unsupported parameter type {tp!r}"
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and out < lo:
        return value, f"{value!r} is below the minimum {_fmt_bound(lo, factor)}"
    if hi is not None and out > hi:
        return value, f"{value!r} is above the maximum {_fmt_bound(hi, factor)}"
    return out, None


def _convert(
    value: Any, tp: Any, meta: Mapping[str, Any], factor: float, key: str, source: str
) -> tuple[Any, list[Problem]]:
    tp, optional = _unwrap_optional(tp)
    if value is None:
        if optional:
            return None, []
        return None, [Problem(source, key, "a value is required (got null)")]
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            return value, [Problem(source, key, f"expected a list, got {value!r}")]
        if len(args) == 2 and args[1] is Ellipsis:
            item_types = [args[0]] * len(value)
        else:
            item_types = list(args)
            if len(item_types) != len(value):
                msg = f"expected a list of {len(item_types)} items, got {len(value)}"
                return value, [Problem(source, key, msg)]
        items, problems = [], []
        for i, (item, itp) in enumerate(zip(value, item_types, strict=True)):
            got, msg = _check_scalar(item, itp, meta, factor)
            if msg:
                problems.append(Problem(source, f"{key}[{i}]", msg))
            items.append(got)
        return tuple(items), problems
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            return value, [Problem(source, key, f"expected a mapping, got {value!r}")]
        try:
            return build(tp, value, source, prefix=key + "."), []  # type: ignore[arg-type]
        except ConfigError as exc:
            return None, exc.problems
    got, msg = _check_scalar(value, tp, meta, factor)
    return got, ([Problem(source, key, msg)] if msg else [])


def build(cls: type[T], data: Mapping[str, Any] | None, source: str, prefix: str = "") -> T:
    """Build the frozen settings object ``cls`` from ``data``, or raise listing every problem."""
    data = {} if data is None else data
    problems: list[Problem] = []
    if not isinstance(data, Mapping):
        raise ConfigError([Problem(source, prefix.rstrip(".") or "<top>", "expected a mapping")])
    hints = _hints(cls)
    known: dict[str, tuple[str, float]] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        known[f.name] = (f.name, 1.0)
        for stored, (alt, factor) in _ALT_UNITS.items():
            if f.name.endswith(stored):
                known[f.name[: -len(stored)] + alt] = (f.name, factor)
    kwargs: dict[str, Any] = {}
    for raw_key, value in data.items():
        key = f"{prefix}{raw_key}"
        if not isinstance(raw_key, str) or raw_key not in known:
            problems.append(Problem(source, key, "unknown key"))
            continue
        name, factor = known[raw_key]
        if name in kwargs:
            problems.append(Problem(source, key, f"given twice (also as {prefix}{name})"))
            continue
        f = next(x for x in dataclasses.fields(cls) if x.name == name)  # type: ignore[arg-type]
        got, errs = _convert(value, hints[name], f.metadata, factor, key, source)
        problems.extend(errs)
        if not errs:
            kwargs[name] = got
    if problems:
        raise ConfigError(problems)
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:  # cross-field checks in __post_init__
        raise ConfigError([Problem(source, prefix.rstrip(".") or "<top>", str(exc))]) from exc
    return obj


def read_yaml(path: str | Path) -> Any:
    """The parsed content of a YAML file; unreadable or unparsable files are ConfigErrors."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([Problem(source, "<file>", f"cannot read: {exc.strerror}")]) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([Problem(source, "<file>", f"not valid YAML: {exc}")]) from exc


def load_yaml(path: str | Path, cls: type[T]) -> T:
    """Load ``path`` (YAML) into ``cls``; unreadable or unparsable files are ConfigErrors too."""
    return build(cls, read_yaml(path), str(path))


def _mavlink_name(prefix: str, name: str | tuple[str, ...] | None) -> Any:
    """``name`` (or each of a tuple of names) with the sections' MAVLink prefix in front."""
    if name is None or not prefix:
        return name
    if isinstance(name, tuple):
        return tuple(f"{prefix}_{n}" for n in name)
    return f"{prefix}_{name}"


def iter_params(
    cls: type, prefix: str = "", live: bool = False, mavlink: str = ""
) -> Iterator[ParamInfo]:
    """Every declared parameter of ``cls`` (recursing into sections) as flat dotted keys
    (``live``: the enclosing section is live, so is every parameter in it; ``mavlink``:
    the enclosing sections' MAVLink name prefix)."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        meta = f.metadata
        if dataclasses.is_dataclass(tp):
            inner = live or bool(meta.get("live"))
            inner_mav = "_".join(p for p in (mavlink, meta.get("mavlink", "")) if p)
            sub: type = tp  # type: ignore[assignment]
            yield from iter_params(sub, f"{prefix}{f.name}.", inner, inner_mav)
            continue
        yield ParamInfo(
            key=f"{prefix}{f.name}",
            default=f.default,
            lo=meta.get("lo"),
            hi=meta.get("hi"),
            unit=meta.get("unit", ""),
            doc=meta.get("doc", ""),
            choices=meta.get("choices"),
            kind=tp,
            live=live or bool(meta.get("live")),
            mavlink=_mavlink_name(mavlink, meta.get("mavlink")),
        )


def declared_bounds(cls: type, name: str) -> tuple[float, float]:
    """The declared ``(lo, hi)`` of field ``name`` of settings class ``cls``: where a value
    from outside (a flight controller's parameter) must meet the same bounds as the
    setting it stands for, the bound is read from the one declaration."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if lo is None or hi is None:
        raise ValueError(f"{cls.__name__}.{name} declares no bounds")
    return float(lo), float(hi)


def get_path(obj: Any, key: str) -> Any:
    """Value at a dotted key of a settings object."""
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def replace_path(obj: T, key: str, value: Any, source: str = "<runtime>", _prefix: str = "") -> T:
    """A copy of ``obj`` with the dotted ``key`` set to ``value``, checked against its declaration.

    Used for live parameter changes (MAVLink PARAM_SET): the same bounds as the
    file apply, and the same ConfigError names what was wrong.
    """
    head, _, rest = key.partition(".")
    full = _prefix + key
    fdict = {f.name: f for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    if head not in fdict:
        raise ConfigError([Problem(source, full, "unknown key")])
    if rest:
        new_value = replace_path(getattr(obj, head), rest, value, source, f"{_prefix}{head}.")
    else:
        hints = _hints(type(obj))
        new_value, errs = _convert(value, hints[head], fdict[head].metadata, 1.0, full, source)
        if errs:
            raise ConfigError(errs)
    try:
        return dataclasses.replace(obj, **{head: new_value})  # type: ignore[type-var]
    except (ValueError, TypeError) as exc:
        raise ConfigError([Problem(source, full, str(exc))]) from exc
