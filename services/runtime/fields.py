"""What a config dataclass's fields are and how one value of a field is read: the kind of
each field (`_fields`), a value given as text (a flag or an environment variable) or as
YAML parsed it, and the range, choice and pattern checks of a merged value.

Used by `stare.services.runtime.config` to merge the sources; every error is `ConfigError`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from stare.services.runtime.settings import ConfigError

ENV_PREFIX = "STARE_"


@dataclass(frozen=True)
class _Field:
    name: str
    kind: type  # bool, int, float, str or tuple (of str)
    optional: bool
    default: Any
    meta: Mapping[str, Any]

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def env(self) -> str:
        return ENV_PREFIX + self.name.upper()


def _fields(cls: type) -> dict[str, _Field]:
    """The settable fields of ``cls``: all but those named in its ``FIXED`` class var."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"expected a config dataclass, got {cls!r}")
    hints = typing.get_type_hints(cls)
    fixed = getattr(cls, "FIXED", frozenset())
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in fixed:
            continue
        kind, optional = _kind(hints[f.name], f"{cls.__name__}.{f.name}")
        out[f.name] = _Field(f.name, kind, optional, f.default, f.metadata)
    return out


def _kind(hint: Any, where: str) -> tuple[type, bool]:
    args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _kind(rest[0], where)[0], True
    if origin is tuple and args in ((str, ...),):
        return tuple, False
    if hint in (bool, int, float, str):
        return hint, False
    raise TypeError(f"{where}: unsupported config type {hint!r} "
                    "(use bool, int, float, str, tuple[str, ...], or X | None)")


# --- conversion -------------------------------------------------------------------------

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _from_text(f: _Field, text: str, source: str) -> Any:
    """A value given as text (a flag or an environment variable)."""
    if f.optional and (text.strip() == "" or (
            f.kind is not str and text.strip().lower() in ("none", "null"))):
        return None  # an empty value means "not set" (and none/null, but not for text)
    if f.kind is bool:
        low = text.strip().lower()
        if low in _TRUE or low in _FALSE:
            return low in _TRUE
        raise ConfigError(f"{source}: expected a boolean (1/0, true/false), got {text!r}")
    if f.kind is int:
        try:
            return int(text.strip())
        except ValueError:
            raise ConfigError(f"{source}: expected an integer, got {text!r}") from None
    if f.kind is float:
        try:
            return float(text.strip())
        except ValueError:
            raise ConfigError(f"{source}: expected a number, got {text!r}") from None
    if f.kind is tuple:
        return tuple(item.strip() for item in text.split(",") if item.strip())
    return text


def _from_yaml(f: _Field, value: Any, source: str) -> Any:
    """A value as YAML parsed it: types must already match (ints are accepted as floats)."""
    if value is None:
        if f.optional:
            return None
        raise ConfigError(f"{source}: may not be null")
    if f.kind is bool:
        ok = isinstance(value, bool)
    elif f.kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif f.kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif f.kind is tuple:
        if isinstance(value, str):
            value = [value]
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        value = tuple(value) if ok else value
    else:
        ok = isinstance(value, str)
    if not ok:
        want = {bool: "a boolean", int: "an integer", float: "a number",
                tuple: "a list of strings", str: "a string (quote it)"}[f.kind]
        raise ConfigError(f"{source}: expected {want}, got {type(value).__name__} {value!r}")
    return value


def _check(f: _Field, value: Any, source: str) -> None:
    """Range, choice and pattern checks of one merged value."""
    if value is None:
        return
    meta = f.meta
    lo, hi = meta.get("min"), meta.get("max")
    if f.kind in (int, float):
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{f.name} (from {source}) must be finite, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(
                f"{f.name} (from {source}) = {value!r} is out of range "
                f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]")
    items = value if f.kind is tuple else (value,) if f.kind is str else ()
    for item in items:
        choices, pattern = meta.get("choices"), meta.get("pattern")
        if choices is not None and item not in choices:
            raise ConfigError(
                f"{f.name} (from {source}) = {item!r} is not one of: {', '.join(choices)}")
        if pattern is not None and not re.fullmatch(pattern, item):
            raise ConfigError(
                f"{f.name} (from {source}) = {item!r} does not match {pattern}")

