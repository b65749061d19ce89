"""Declarative field ranges and the validation every config section shares.

Each numeric field carries its allowed range in the dataclass field metadata, so the
range is written once and used by validation, error messages and the docs alike.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import math
import numbers
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, Literal, get_args, get_origin

import numpy as np


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type, or out of its allowed range."""


def did_you_mean(word: Any, choices: Iterable[Any]) -> str:
    """``"; did you mean 'x'?"`` for the choice closest to `word`, or ``""`` when none is close.

    The one did-you-mean helper of the project (unknown keys, names and presets use it).
    """
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


def is_integer(value: Any) -> bool:
    """True for Python and numpy integers (``np.int64`` included), False for bools."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def is_bool(value: Any) -> bool:
    """True for ``True``/``False`` and numpy's bools."""
    return isinstance(value, (bool, np.bool_))


FIELD_REGISTRIES: dict[str, Mapping[str, Any]] = {}
"""Registries (`uav_marl.config.registry.Registry`) keyed by the config field path they serve
('section.field'); a name registered there is an allowed value of that ``Literal`` field."""


def allowed_names(path: str, literal: tuple[Any, ...]) -> tuple[Any, ...]:
    """The allowed values of ``Literal`` field `path`: its built-in names, then any registered ones."""
    registry = FIELD_REGISTRIES.get(path)
    extra = tuple(name for name in registry if name not in literal) if registry is not None else ()
    return literal + extra


def bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
            le: float | None = None, lt: float | None = None) -> Any:
    """A dataclass field with an allowed numeric range (None: unbounded on that side)."""
    return dataclasses.field(default=default, metadata={"ge": ge, "gt": gt, "le": le, "lt": lt})


def switch(default: bool) -> Any:
    """A boolean field that turns a component on or off (`WindConfig`'s wind components): presets
    name the components they turn on, and set every other switch off."""
    return dataclasses.field(default=default, metadata={"switch": True})


def switches(cls: type) -> tuple[str, ...]:
    """The names of dataclass `cls`'s `switch` fields, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("switch"))


def describe_range(meta: typing.Mapping[str, Any]) -> str:
    """Human-readable range such as '>= 0 and < 1' from field metadata."""
    parts = [f"{op} {meta[key]:g}" for key, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"))
             if meta.get(key) is not None]
    return " and ".join(parts)


def _in_range(value: float, meta: typing.Mapping[str, Any]) -> bool:
    checks = (("ge", lambda v, b: v >= b), ("gt", lambda v, b: v > b),
              ("le", lambda v, b: v <= b), ("lt", lambda v, b: v < b))
    return all(meta.get(key) is None or ok(value, meta[key]) for key, ok in checks)


def _is_one_of(value: Any, allowed: tuple[Any, ...]) -> bool:
    try:
        return bool(value in allowed)
    except (TypeError, ValueError):  # e.g. an array, whose comparison has no single truth value
        return False


def _is_point_tuple(tp: Any) -> bool:
    return get_origin(tp) is tuple and get_args(tp) == (tuple[float, float], ...)


def _describe_type(path: str, tp: Any, meta: typing.Mapping[str, Any]) -> str:
    """What field type `tp` accepts, as error messages say it ('an integer >= 1', "'auto'")."""
    if get_origin(tp) is Literal:
        allowed = allowed_names(path, get_args(tp))
        return ("" if len(allowed) == 1 else "one of ") + ", ".join(map(repr, allowed))
    if tp is type(None):
        return "null"
    descriptions = {str: "a string", bool: "true or false", int: f"an integer {describe_range(meta)}",
                    float: f"a finite number {describe_range(meta)}"}
    if tp in descriptions:
        return descriptions[tp].rstrip()
    if _is_point_tuple(tp):
        return "a list of finite [x, y] points"
    if dataclasses.is_dataclass(tp):
        return f"a {tp.__name__}"
    raise TypeError(f"unsupported config field type {tp!r} at {path}")  # a bug in the schema


def _coerce_union(path: str, value: Any, members: tuple[Any, ...], meta: typing.Mapping[str, Any]) -> Any:
    """`value` as the first member of a Union field that accepts it (None when the Union allows
    None), or a ConfigError listing what every member allows. A field's range applies to each
    numeric member; an optional field of one type keeps that type's own message."""
    options = [m for m in members if m is not type(None)]
    allowed = [_describe_type(path, m, meta) for m in members]  # an unsupported member fails on any value
    if value is None and len(options) < len(members):
        return None
    if len(options) == 1:
        return _coerce(path, value, options[0], meta)
    for option in options:
        with contextlib.suppress(ConfigError):
            return _coerce(path, value, option, meta)
    raise ConfigError(f"{path}: got {value!r}; allowed: {' or '.join(allowed)}")


def _coerce(path: str, value: Any, tp: Any, meta: typing.Mapping[str, Any]) -> Any:
    """Return `value` converted to the field type `tp`, or raise ConfigError naming `path`.

    Handles bool, int, float and str, ``Literal`` names (and the names registered for the field),
    lists of points, nested sections and Unions of these (``float | None``, ``float | Literal["auto"]``).
    """
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return _coerce_union(path, value, get_args(tp), meta)
    if origin is Literal:
        allowed = allowed_names(path, get_args(tp))
        if not _is_one_of(value, allowed):
            hint = did_you_mean(value, allowed) if isinstance(value, str) else ""
            raise ConfigError(f"{path}: got {value!r}; allowed: {', '.join(map(repr, allowed))}{hint}")
        return str(value) if isinstance(value, str) else value  # numpy strings become str
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: got {value!r}; expected a string")
        return str(value)  # numpy strings become str
    if tp is bool:
        if not is_bool(value):
            raise ConfigError(f"{path}: got {value!r}; expected true or false")
        return bool(value)
    if tp is int:
        if not is_integer(value):
            raise ConfigError(f"{path}: got {value!r}; expected an integer {describe_range(meta)}".rstrip())
        value = int(value)
        if not _in_range(value, meta):
            raise ConfigError(f"{path}: got {value}; allowed: an integer {describe_range(meta)}")
        return value
    if tp is float:
        if is_bool(value) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{path}: got {value!r}; expected a number {describe_range(meta)}".rstrip())
        value = float(value)
        if not math.isfinite(value) or not _in_range(value, meta):
            raise ConfigError(f"{path}: got {value:g}; allowed: a finite number {describe_range(meta)}".rstrip())
        return value
    if _is_point_tuple(tp):
        try:
            points = tuple((float(p[0]), float(p[1])) for p in value if len(p) == 2)
            ok = len(points) == len(value) and all(math.isfinite(c) for p in points for c in p)
        except (TypeError, ValueError, IndexError):
            ok = False
        if not ok or isinstance(value, (str, bytes)):
            raise ConfigError(f"{path}: got {value!r}; expected a list of finite [x, y] points")
        return points
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, tp):
            raise ConfigError(f"{path}: got {type(value).__name__}; expected {tp.__name__}")
        return value
    raise TypeError(f"unsupported config field type {tp!r} at {path}")  # a bug in the schema


class Section:
    """Mixin for a frozen config section: coerces, type-checks and range-checks every field.

    Subclasses set ``section`` (the key under the top-level config) and may add cross-field
    checks in ``_check``.
    """

    section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            path = f"{self.section}.{f.name}" if self.section else f.name
            value = _coerce(path, getattr(self, f.name), hints[f.name], f.metadata)
            object.__setattr__(self, f.name, value)
        self._check()

    def _check(self) -> None:
        """Cross-field checks; raise ConfigError naming the field."""

    def fail(self, name: str, message: str) -> typing.NoReturn:
        """Raise a ConfigError for field `name` of this section."""
        raise ConfigError(f"{self.section}.{name}: {message}")
