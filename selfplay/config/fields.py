"""A config section's field checks: each field's type and allowed range, checked when a section
is built, so a bad value fails at once with a one-line :class:`ConfigError`."""

from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import field
from typing import Any, ClassVar, Literal, Mapping, Union, get_args, get_origin, get_type_hints

from selfplay.errors import ConfigError


def _f(default: Any, *, ge: float | None = None, gt: float | None = None,
       le: float | None = None, lt: float | None = None) -> Any:
    """A dataclass field with its allowed range, checked by ``_Section.__post_init__``."""
    bounds = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}
    return field(default=default, metadata={"bounds": bounds})


class _Section:
    """Checks every field's type and range when a section is built (directly or by replace)."""

    section: ClassVar[str]  # the section's key in TrainConfig and in config files

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            name = f"{self.section}.{f.name}"
            value = _coerce(name, getattr(self, f.name), hints[f.name])
            object.__setattr__(self, f.name, value)
            _check_bounds(name, value, f.metadata.get("bounds", {}))


def _describe(tp: Any) -> str:
    """How a field type reads in an error message."""
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        parts = [_describe(a) for a in get_args(tp) if a is not type(None)]
        return " or ".join(parts) + " or null"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _coerce(name: str, value: Any, tp: Any) -> Any:
    """``value`` checked against ``tp`` (ints accepted for floats, integral floats for ints)."""
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(name, value, arg)
            except ConfigError:
                pass
    elif origin is Literal:
        if isinstance(value, str) and value in get_args(tp):
            return value
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"{name} must be a finite number, got {value!r}")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:  # pragma: no cover - a field type this module does not know
        raise TypeError(f"{name}: unsupported config field type {tp!r}")
    raise ConfigError(f"{name} must be {_describe(tp)}, got {value!r} ({type(value).__name__})")


def _check_bounds(name: str, value: Any, bounds: Mapping[str, float]) -> None:
    if value is None:
        return
    for op, limit in bounds.items():
        ok = {"ge": value >= limit, "gt": value > limit, "le": value <= limit, "lt": value < limit}[op]
        if not ok:
            symbol = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}[op]
            raise ConfigError(f"{name} must be {symbol} {limit}, got {value!r}")
