"""Opening Zenoh sessions the same way everywhere, and publisher QoS from `stare.schemas.keys`.

`zenoh_config` turns a `SessionConfig` into a ``zenoh.Config`` (after zenoh-python's
examples/common/common.py: an optional config file first, then flags on top, every value
JSON-encoded for ``insert_json5``):

* ``mode``: as given, else client when there are endpoints to connect to, else peer.
* ``connect/endpoints``, ``listen/endpoints``: as given. Without listen endpoints, peers
  listen on ``tcp/127.0.0.1:0`` (loopback, any port) and routers on
  ``tcp/127.0.0.1:7447`` instead of Zenoh's default of every interface; clients never
  listen.
* discovery: multicast scouting *and* gossip are off unless ``scouting`` is set, so a
  process only talks to the endpoints it was given (no surprise links to other hosts'
  sessions). Note that Zenoh peers expect a full mesh: peers behind a router do not see
  each other's data without gossip, which is why services default to client mode.
* ``scouting/delay`` 0 when scouting is off (nothing to wait for: opens ~0.5 s faster).
* ``connect/timeout_ms``: how long start-up keeps trying the connect endpoints.
* routers enable their admin space read-only (never writable), as zenohd does.
* routers and peers keep the wait before Zenoh closes a link that blocks (a subscriber
  frozen under blocking congestion control) under the lease (`block_wait_under_lease`):
  half of it when a configuration file shortens the lease below the wait (the defaults,
  5 s of 10 s, are left alone). Clients keep theirs: a publisher held up by its router
  must not close its own link before the router has closed the frozen one's.
* access control (`security_entries`, with `stare.services.runtime.security`):
  ``--user``/``--password-file``
  (the password read from the file), TLS certificates, and for a router its
  ``--auth-dictionary`` and the ACL of ``--security FILE``.

`open_session` opens it and turns Zenoh's connection error into `SessionError`; the
session is a context manager and must always be closed (``with``/``finally``): a process
with an open session and callback subscribers hangs at exit.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import zenoh

from stare.schemas import keys
from stare.services.runtime import security
from stare.services.runtime.config import DEFAULT_ROUTER, SessionConfig
from stare.services.runtime.security import SecurityError

#: Where a peer listens when not told (loopback only, a free port).
PEER_LISTEN = "tcp/127.0.0.1:0"


class SessionError(RuntimeError):
    """The session could not be opened (typically: no router reachable)."""


def zenoh_config(config: SessionConfig) -> zenoh.Config:
    """The ``zenoh.Config`` for ``config`` (see the module docstring)."""
    conf = zenoh.Config.from_file(config.zenoh_config) if config.zenoh_config else zenoh.Config()
    mode = config.session_mode
    _insert(conf, "mode", mode)
    _insert(conf, "connect/endpoints", list(config.endpoints))
    if config.listen:
        listen = list(config.listen)
    elif mode == "peer":
        listen = [PEER_LISTEN]
    elif mode == "client":
        listen = []
    else:  # a router must listen somewhere: loopback by default, not every interface
        listen = [DEFAULT_ROUTER]
    _insert(conf, "listen/endpoints", listen)
    _insert(conf, "scouting/multicast/enabled", config.scouting)
    _insert(conf, "scouting/gossip/enabled", config.scouting)
    if not config.scouting:
        _insert(conf, "scouting/delay", 0)
    if config.endpoints:
        _insert(conf, "connect/timeout_ms", int(config.connect_timeout * 1000))
    if mode == "router":  # read-only admin space: how `stare router` learns its locators
        _insert(conf, "adminspace/enabled", True)
        _insert(conf, "adminspace/permissions", {"read": True, "write": False})
    for key, value in security_entries(config):
        _insert(conf, key, value)
    if mode != "client":  # what routes (a router, peers) must not be held up past the lease
        block_wait_under_lease(conf)
    return conf


_LEASE = "transport/link/tx/lease"  # ms
_BLOCK_WAIT = "transport/link/tx/queue/congestion_control/block/wait_before_close"  # us


def block_wait_under_lease(conf: zenoh.Config) -> int | None:
    """Keep Zenoh's wait before it closes a blocked link under the lease: set it to half
    the lease when it is not shorter; the new wait (us), None when left alone.

    A router whose link to a frozen subscriber blocks (reliable data, blocking congestion
    control: the lossless pixel kinds, the loop's messages) stops reading the other links
    while it waits; longer than the lease, it misses their keep-alives and drops their
    sessions too, so one frozen recorder would cost every consumer messages. Under the
    lease, the router closes the frozen one's link alone (what it missed is then counted
    and reported by name, docs/operations.md)."""
    lease_ms = json.loads(conf.get_json(_LEASE))
    wait_us = json.loads(conf.get_json(_BLOCK_WAIT))
    if wait_us < lease_ms * 1000:
        return None
    wait_us = lease_ms * 500
    _insert(conf, _BLOCK_WAIT, wait_us)
    return wait_us


def security_entries(config: SessionConfig) -> list[tuple[str, Any]]:
    """Zenoh config entries for the access-control flags of ``config`` (and a router's
    ``auth_dictionary`` and ``security``); `SecurityError` on a missing or unreadable
    secret. The password is read from ``password_file`` here, at the last moment."""
    out: list[tuple[str, Any]] = []
    router = config.session_mode == "router"
    security_file = getattr(config, "security", None)
    if security_file:
        out += security.load_security_file(security_file).router_entries()
    dictionary = getattr(config, "auth_dictionary", None)
    if dictionary:
        security.read_dictionary(dictionary, "--auth-dictionary")
        out.append((security.USRPWD_CONFIG + "dictionary_file", dictionary))
    if (config.user is None) != (config.password_file is None):
        raise security.SecurityError("--user and --password-file go together")
    if config.user is not None:
        out.append((security.USRPWD_CONFIG + "user", config.user))
        password = security.read_password(config.password_file, "--password-file")
        out.append((security.USRPWD_CONFIG + "password", password))
    if (config.tls_certificate is None) != (config.tls_private_key is None):
        raise security.SecurityError("--tls-certificate and --tls-private-key go together")
    for flag, path in (("--tls-root-ca", config.tls_root_ca),
                       ("--tls-certificate", config.tls_certificate),
                       ("--tls-private-key", config.tls_private_key)):
        if path is not None:  # Zenoh's own error would not name the flag
            security.read_text(path, flag)
    if config.tls_root_ca is not None:
        out.append((security.TLS_CONFIG + "root_ca_certificate", config.tls_root_ca))
    if config.tls_certificate is not None:
        sides = ("listen", "connect") if router else ("connect",)
        for side in sides:
            out.append((security.TLS_CONFIG + f"{side}_certificate", config.tls_certificate))
            out.append((security.TLS_CONFIG + f"{side}_private_key", config.tls_private_key))
    if config.tls_mtls:
        out.append((security.TLS_CONFIG + "enable_mtls", True))
    return out


def _insert(conf: zenoh.Config, key: str, value: Any) -> None:
    conf.insert_json5(key, json.dumps(value))


def open_session(config: SessionConfig) -> zenoh.Session:
    """Open a session for ``config``; `SessionError` with a readable reason on failure.

    Use it as ``with open_session(config) as session: ...``.
    """
    try:
        conf = zenoh_config(config)
    except zenoh.ZError as exc:
        raise SessionError(f"bad Zenoh configuration: {_first_line(exc)}") from exc
    except SecurityError as exc:
        raise SessionError(str(exc)) from exc
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        text = _first_line(exc)
        if config.endpoints and "connect" in text.lower():
            where = ", ".join(config.endpoints)
            # A refused login or certificate looks the same: the link never opens.
            hint = ("is `stare router` running, and does it accept this --user/--password-file"
                    " and these certificates?" if config.user or config.tls_root_ca
                    else "is `stare router` running?" if config.connect
                    else "start `stare router`, or give --connect ENDPOINT or --listen ENDPOINT")
            raise SessionError(
                f"no Zenoh router reachable at {where} within {config.connect_timeout:g} s "
                f"({hint}): {text}") from exc
        raise SessionError(f"cannot open Zenoh session: {text}") from exc


def _first_line(exc: BaseException) -> str:
    """Zenoh errors end with a source location (`` at /root/.cargo/...``): drop it."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    cut = text.find(" at /")
    return text[:cut].rstrip() if cut > 0 else text


def publisher_options(key: str, lossless: Sequence[str] = ()) -> dict[str, Any]:
    """``declare_publisher`` keyword arguments for ``key`` from `stare.schemas.keys.QOS`.

    Droppable kinds use CongestionControl.DROP (a slow subscriber loses samples instead of
    stalling the publisher and everything else it sends), the rest BLOCK; reliability,
    priority and express follow the table. Kinds named in ``lossless``
    (`ServiceConfig.lossless`) are sent reliably and BLOCK like the loop's messages.
    """
    kind = keys.parse(key).kind
    qos = keys.QOS[kind]
    lossless_kind = kind.value in lossless
    return {
        "priority": getattr(zenoh.Priority, qos.priority.upper()),
        "congestion_control": (zenoh.CongestionControl.DROP
                               if qos.droppable and not lossless_kind
                               else zenoh.CongestionControl.BLOCK),
        "express": qos.express,
        "reliability": (zenoh.Reliability.RELIABLE if qos.reliable or lossless_kind
                        else zenoh.Reliability.BEST_EFFORT),
    }
