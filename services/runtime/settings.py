"""The settings every process shares, as typed frozen dataclasses: `SessionConfig` (how to
join the Zenoh network), `ServiceConfig` (what every service has), `setting` (a field with
its help text and constraints) and `ConfigError`.

How they are read from defaults, a YAML file, the environment and flags is
`stare.services.runtime.config`, which re-exports all of these; this module does not
import zenoh.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from stare.schemas.codec import MAX_PAYLOAD_BYTES
from stare.schemas.types import NAME_MAX_LENGTH

MODES = ("client", "peer", "router")
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")
#: The router's well-known endpoint (loopback only).
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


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

