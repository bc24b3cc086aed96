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

Why not pydantic-settings: it has all four sources, but it merges them before validating,
so an error cannot say which source a bad value came from (``window (from --window) = 0
is out of range [1, 100]`` becomes "Input should be greater than or equal to 1" with no
source and one bound); it takes YAML ``true`` and ``3.0`` for an int, cannot leave a
field out of one source (``FIXED``), and reads the environment when a config is built in
code. Matching today's messages and rules took seven work-arounds and still failed 18 of
this module's 26 behaviour checks (a prototype, December 2026). msgspec's ``convert``
could replace the per-type checks below but saves about 40 lines for vaguer messages.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import os
import re
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from stare.schemas.codec import MAX_PAYLOAD_BYTES
from stare.schemas.types import NAME_MAX_LENGTH

log = logging.getLogger("stare.services.runtime")

ENV_PREFIX = "STARE_"
ENV_CONFIG = "STARE_CONFIG"
MODES = ("client", "peer", "router")
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")
#: The router's well-known endpoint (loopback only).
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

C = TypeVar("C", bound="SessionConfig")


class ConfigError(ValueError):
    """A bad setting: unknown key, wrong type, out of range, unreadable file."""


def setting(
    default: Any,
    help: str,
    *,
    min: float | None = None,
    max: float | None = None,
    choices: Sequence[str] | None = None,
    pattern: str | None = None,
) -> Any:
    """A dataclass field with a help text and optional constraints (checked on load).

    ``min``/``max`` bound numbers (inclusive), ``choices`` and ``pattern`` (a regular
    expression that must match the whole value) constrain strings and list items.
    """
    meta = {"help": help, "min": min, "max": max, "choices": choices, "pattern": pattern}
    return dataclasses.field(default=default, metadata=meta)


#: A key-expression-safe name (stare.schemas.types.NAME_PATTERN, with its length limit).
_NAME = rf"[A-Za-z0-9_-]{{1,{NAME_MAX_LENGTH}}}"


@dataclass(frozen=True, kw_only=True)
class SessionConfig:
    """How to join the Zenoh network (shared by services, the router and `stare status`).

    A subclass may pin fields to their defaults by naming them in ``FIXED``: they get no
    flag, environment variable or file key.
    """

    FIXED: ClassVar[frozenset[str]] = frozenset()
    #: Where to connect when nothing is said about the network (no --connect, --listen
    #: or --mode): nowhere here; services join the well-known router (`ServiceConfig`).
    DEFAULT_CONNECT: ClassVar[tuple[str, ...]] = ()

    connect: tuple[str, ...] = setting(
        (), "Zenoh endpoint to connect to (repeatable); services default to the local "
            f"`stare router`, {DEFAULT_ROUTER}, unless --listen or --mode is given")
    listen: tuple[str, ...] = setting(
        (), "Zenoh endpoint to listen on (repeatable); peers default to tcp/127.0.0.1:0")
    mode: str | None = setting(
        None, "Zenoh session mode (default: client when connecting, else peer)",
        choices=MODES)
    scouting: bool = setting(
        False, "enable multicast scouting and gossip discovery (off: only the given endpoints)")
    connect_timeout: float = setting(
        10.0, "seconds to keep trying the --connect endpoints at start-up", min=0.0, max=3600.0)
    zenoh_config: str | None = setting(
        None, "a Zenoh JSON5 config file loaded first; the flags above override it")
    log_level: str = setting("info", "Python log level (zenoh's own logs: RUST_LOG)",
                             choices=LOG_LEVELS)
    # Access control (stare.services.runtime.security): the password is only ever read from a
    # file, never
    # taken as a flag or variable, so it does not show in `ps` or /proc/PID/environ.
    user: str | None = setting(
        None, "Zenoh user name for user/password authentication (needs --password-file)")
    password_file: str | None = setting(
        None, "file holding the Zenoh password of --user (first line; keep it mode 0600)")
    tls_root_ca: str | None = setting(
        None, "CA certificate (PEM) that tls/ endpoints' certificates must be signed by")
    tls_certificate: str | None = setting(
        None, "this process's TLS certificate (PEM): a client's for mTLS, a router's to "
              "listen with")
    tls_private_key: str | None = setting(
        None, "the private key (PEM) of --tls-certificate")
    tls_mtls: bool = setting(
        False, "mutual TLS: a router requires client certificates signed by --tls-root-ca")

    @property
    def endpoints(self) -> tuple[str, ...]:
        """The endpoints actually connected to: ``connect``, else ``DEFAULT_CONNECT`` when
        neither ``listen`` nor ``mode`` is given either."""
        if self.connect or self.listen or self.mode:
            return self.connect
        return self.DEFAULT_CONNECT

    @property
    def session_mode(self) -> str:
        """The mode actually used: ``mode``, else client with endpoints to connect to."""
        return self.mode or ("client" if self.endpoints else "peer")


#: The droppable kinds of bulk data `ServiceConfig.lossless` may make lossless.
LOSSLESS_KINDS = ("preview", "crops", "frames")


@dataclass(frozen=True, kw_only=True)
class ServiceConfig(SessionConfig):
    """Settings every service has; a service's own config derives from this.

    A service started with no network flags connects to `stare router` on its
    well-known loopback endpoint: as a peer with scouting off it would reach nobody.
    """

    DEFAULT_CONNECT: ClassVar[tuple[str, ...]] = (DEFAULT_ROUTER,)

    camera: str = setting("cam0", "camera id this instance works on", pattern=_NAME)
    instance: str | None = setting(
        None, "instance name, unique per service (default: the service name)", pattern=_NAME)
    stats_interval: float = setting(
        5.0, "seconds between ServiceStats messages", min=0.05, max=3600.0)
    heartbeat_interval: float = setting(
        1.0, "seconds between Heartbeat messages", min=0.05, max=60.0)
    max_payload_bytes: int = setting(
        MAX_PAYLOAD_BYTES, "larger payloads are counted in decode_errors and dropped",
        min=1, max=2**31 - 1)
    queue_droppable: int = setting(
        4, "queue length per droppable subscription (oldest dropped when full)",
        min=1, max=100_000)
    queue_reliable: int = setting(
        10_000, "queue length per reliable subscription (newest dropped, loudly, when full)",
        min=1, max=10_000_000)
    lossless: tuple[str, ...] = setting(
        (), "kinds of bulk data sent reliably, blocking under congestion instead of dropped "
            "(a slow subscriber slows the publisher down); the recorder's queues of these "
            "kinds wait instead of dropping: a lossless recording (repeatable)",
        choices=LOSSLESS_KINDS)


# --- field introspection ----------------------------------------------------------------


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
