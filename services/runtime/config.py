"""Typed service configuration: one frozen dataclass per service, read in one place.

A service declares its settings as a frozen, keyword-only dataclass deriving from
`ServiceConfig` (which carries the flags every service shares), each field made with
`setting` so it has a help text and, where it makes sense, a range::

    @dataclass(frozen=True, kw_only=True)
    class TrackerConfig(ServiceConfig):
        window: int = setting(10, "steps kept per track", min=1, max=1000)

    config = load_config(TrackerConfig, argv, env)

Sources, lowest to highest precedence (a later one overrides an earlier one, field by
field)::

    field default  <  YAML file (--config FILE, or STARE_CONFIG)  <  STARE_<FIELD>  <  --flag

* The YAML file is a flat mapping of field names (``stats_interval`` or
  ``stats-interval``); an unknown key is an error that names it and lists the valid ones.
* ``STARE_<FIELD>`` is the field name upper-cased (``STARE_STATS_INTERVAL``); lists are
  comma-separated and booleans are 1/0, true/false, yes/no, on/off. Other ``STARE_*``
  variables are ignored (services may share one environment) but logged as a warning.
* ``--field-name`` on the command line; repeatable for list fields (``--connect A
  --connect B``), ``--flag/--no-flag`` for booleans. An unknown flag is an error listing
  the valid ones.

Every value is checked against its type, ``choices``, ``min``/``max`` and ``pattern``
after merging; an error names the field, the source it came from and the allowed range.
All errors are `ConfigError`. This module does not import zenoh.

This module merges the sources; the dataclasses (`SessionConfig`, `ServiceConfig`,
`setting`, `ConfigError`) are in `stare.services.runtime.settings` and the per-field
readers and checks in `stare.services.runtime.fields`, both re-exported here.

Why not pydantic-settings: it has all four sources, but it merges them before validating,
so an error cannot say which source a bad value came from (``window (from --window) = 0
is out of range [1, 100]`` becomes "Input should be greater than or equal to 1" with no
source and one bound); it takes YAML ``true`` and ``3.0`` for an int, cannot leave a
field out of one source (``FIXED``), and reads the environment when a config is built in
code. Matching today's messages and rules took seven work-arounds and still failed 18 of
this module's 26 behaviour checks (a prototype, December 2026). msgspec's ``convert``
could replace the per-type checks (`fields`) but saves about 40 lines for vaguer messages.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

# The settings and the field readers live beside this module; their public names are
# importable from here, where every service looks for them.
from stare.services.runtime.fields import (  # noqa: F401
    ENV_PREFIX,
    _check,
    _Field,
    _fields,
    _from_text,
    _from_yaml,
)
from stare.services.runtime.settings import (  # noqa: F401
    DEFAULT_ROUTER,
    LOG_LEVELS,
    LOSSLESS_KINDS,
    MODES,
    ConfigError,
    ServiceConfig,
    SessionConfig,
    setting,
)

log = logging.getLogger("stare.services.runtime")

ENV_CONFIG = "STARE_CONFIG"

C = TypeVar("C", bound="SessionConfig")


# --- the sources ------------------------------------------------------------------------


def _read_yaml(path: str, fields: Mapping[str, _Field]) -> dict[str, tuple[Any, str]]:
    from stare.services.runtime import safe_yaml

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from None
    try:
        data = safe_yaml.load(text, path)  # aliases, depth and size bounded
    except safe_yaml.YamlLimitError as exc:
        raise ConfigError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, got {type(data).__name__}")
    out = {}
    for key, value in data.items():
        name = str(key).replace("-", "_")
        if name not in fields:
            raise ConfigError(
                f"{path}: unknown key {key!r}; valid keys: {', '.join(sorted(fields))}")
        source = f"{path}: {key}"
        out[name] = (_from_yaml(fields[name], value, source), source)
    return out


# STARE_* variables that are not settings: the config file, and the fault-injection test
# hook read by stare.services.runtime.loop (same name; not imported, to keep this module light).
_NOT_SETTINGS = frozenset({ENV_CONFIG, "STARE_FAULT"})


def _read_env(env: Mapping[str, str], fields: Mapping[str, _Field]) -> dict[str, tuple]:
    out = {}
    by_env = {f.env: f for f in fields.values()}
    for var, text in env.items():
        if not var.startswith(ENV_PREFIX) or var in _NOT_SETTINGS:
            continue
        f = by_env.get(var)
        if f is None:
            log.warning("ignoring %s: not a setting of this service (valid: %s)",
                        var, ", ".join(sorted(by_env)))
            continue
        out[f.name] = (_from_text(f, text, var), var)
    return out


#: What one item of a list setting is, for --help (the default: the setting's name).
_LIST_METAVARS = {"connect": "ENDPOINT", "listen": "ENDPOINT", "keys": "KEY_EXPR",
                  "recording": "FILE.mcap", "wait_for": "SERVICE"}


def add_config_arguments(parser: argparse.ArgumentParser, cls: type[SessionConfig]) -> None:
    """Add one flag per field of ``cls`` (plus ``--config FILE``) to ``parser``.

    Flags default to "not given" so that the environment and the file can fill them.
    """
    parser.add_argument("--config", metavar="FILE.yaml", default=argparse.SUPPRESS,
                        help=f"YAML file of settings (or ${ENV_CONFIG}); "
                             "precedence: flags > STARE_* env > file > defaults")
    for f in _fields(cls).values():
        meta = f.meta
        bits = [meta.get("help") or ""]
        if meta.get("min") is not None or meta.get("max") is not None:
            bits.append(f"range [{meta.get('min')}, {meta.get('max')}]")
        if f.default not in (None, ()):
            bits.append(f"default {f.default!r}")
        bits.append(f"env {f.env}")
        help_text = "; ".join(b for b in bits if b).replace("%", "%%")
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS,
                                  "help": help_text}
        if f.kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["metavar"] = _LIST_METAVARS.get(f.name, f.name.upper()) \
                if f.kind is tuple else f.name.upper()
            if meta.get("choices"):
                kwargs["choices"] = list(meta["choices"])
                kwargs["metavar"] = "|".join(meta["choices"])
            if f.kind is tuple:
                kwargs["action"] = "append"
        parser.add_argument(f.flag, **kwargs)


def config_from_args(
    cls: type[C], args: argparse.Namespace, env: Mapping[str, str] | None = None
) -> C:
    """Build ``cls`` from parsed flags (see `add_config_arguments`), ``env`` and the file."""
    fields = _fields(cls)
    env = os.environ if env is None else env
    given = vars(args)
    merged: dict[str, tuple[Any, str]] = {}
    path = given.get("config") or env.get(ENV_CONFIG) or None
    if path:
        merged.update(_read_yaml(path, fields))
    merged.update(_read_env(env, fields))
    for name, f in fields.items():
        if name not in given:
            continue
        value = given[name]
        if isinstance(value, bool) or value is None:
            merged[name] = (value, f.flag)
        elif isinstance(value, list):
            merged[name] = (tuple(value), f.flag)
        else:
            merged[name] = (_from_text(f, value, f.flag), f.flag)
    values = {}
    for name, (value, source) in merged.items():
        _check(fields[name], value, source)
        values[name] = value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:  # a subclass's own __post_init__ checks
        raise ConfigError(str(exc)) from exc


def load_config(
    cls: type[C],
    argv: Sequence[str] | None = None,
    env: Mapping[str, str] | None = None,
    *,
    prog: str | None = None,
    description: str | None = None,
) -> C:
    """Read ``cls`` from ``argv`` (default ``sys.argv[1:]``), ``env`` (default the process
    environment) and the optional YAML file; `ConfigError` on any bad setting.

    ``--help`` prints the generated help and raises ``SystemExit(0)`` as argparse does.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description, allow_abbrev=False)
    add_config_arguments(parser, cls)
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args, extra = _parse(parser, argv)
    except argparse.ArgumentError as exc:
        raise ConfigError(str(exc)) from None
    if extra:
        flags = sorted(a.option_strings[-1] for a in parser._actions if a.option_strings)
        raise ConfigError(
            f"unknown argument {extra[0]!r}; valid flags: {', '.join(flags)}")
    return config_from_args(cls, args, env)


def _parse(parser: argparse.ArgumentParser, argv: list[str]):
    parser.exit_on_error = False
    return parser.parse_known_args(argv)


def config_or_exit(
    cls: type[C],
    argv: Sequence[str] | None = None,
    env: Mapping[str, str] | None = None,
    *,
    prog: str | None = None,
) -> C:
    """`load_config`, printing a `ConfigError` as ``prog: error: ...`` and exiting with 2."""
    try:
        return load_config(cls, argv, env, prog=prog)
    except ConfigError as exc:
        print(f"{prog or Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def describe(config: SessionConfig, everything: bool = False) -> str:
    """The settings that differ from their defaults (``everything``: all of them), for the
    start-up log: one short line, not forty ``name=default`` pairs."""
    shown = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if everything or f.default is dataclasses.MISSING or value != f.default:
            shown.append(f"{f.name}={value!r}")
    return " ".join(shown) or "all defaults"


def limit_blas_threads() -> None:
    """One BLAS thread for this process: the tracker's person-window perceptron does small
    matrix products (2,000 x 55 by 55 x 32 per frame) that gain nothing from OpenBLAS's
    worker threads, whose spinning cost 60 % more CPU than the products (`stare
    track-eval`: 18.2 against 11.2 s) and competes with the other front-end processes."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
