"""An embedded Zenoh router: a Python session in router mode (no plugins needed).

::

    stare router [--listen tcp/127.0.0.1:7447 ...] [--config FILE.yaml]
                 [--security PIPELINE.yaml] [--auth-dictionary FILE] [--tls-* FILE ...]
    python -m stare.services.router [same flags]

Listens on ``tcp/127.0.0.1:7447`` unless told otherwise (loopback only), with multicast
scouting and gossip off (``--scouting`` turns them on). Prints the endpoints it listens
on, one line each (``listening on ENDPOINT``), then runs until SIGINT/SIGTERM and closes
the session. Exit status 0 after a signal, 1 if the router cannot start (port in use),
2 for bad settings.

Access control (`stare.services.runtime.security`): ``--security PIPELINE.yaml`` applies the file's
``security:`` section (TLS listen certificates, the user/password dictionary, the ACL);
``--auth-dictionary`` and the ``--tls-*`` flags set those parts by hand (the router's
``--tls-certificate`` is both the one it listens with and the one it connects to other
routers with), ``--user``/``--password-file`` log it in to a router it connects to.

Importing this module does not import zenoh (``stare`` imports it for its flags).
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
from dataclasses import dataclass
from typing import Any, ClassVar

from stare.services.runtime.config import DEFAULT_ROUTER, SessionConfig, config_or_exit, setting

log = logging.getLogger("stare.services.router")


@dataclass(frozen=True, kw_only=True)
class RouterConfig(SessionConfig):
    """The router's settings: `SessionConfig` in router mode, on loopback port 7447."""

    FIXED: ClassVar[frozenset[str]] = frozenset({"mode"})

    listen: tuple[str, ...] = setting(
        (DEFAULT_ROUTER,), "Zenoh endpoint to listen on (repeatable)")
    mode: str | None = "router"
    connect: tuple[str, ...] = setting((), "another router to connect to (repeatable)")
    security: str | None = setting(
        None, "a pipeline file whose `security:` section (TLS, auth dictionary, ACL) to apply")
    auth_dictionary: str | None = setting(
        None, "file of `user:password` lines: refuse sessions that do not log in as one")

    def __post_init__(self) -> None:
        if not self.listen:
            raise ValueError("the router needs at least one --listen endpoint")


def main(config: RouterConfig, *, out=None) -> int:
    """Run the router until SIGINT/SIGTERM; see the module docstring."""
    import zenoh

    from stare.services.runtime.session import SessionError, open_session
    from stare.services.runtime.shell import configure_logging

    out = sys.stdout if out is None else out
    configure_logging(config.log_level)
    if config.security:  # a bad section is a bad setting (2), not a failed start (1)
        from stare.services.runtime.security import SecurityError, load_security_file

        try:
            load_security_file(config.security).router_entries()
        except SecurityError as exc:
            print(f"stare router: error: {exc}", file=sys.stderr)
            return 2
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            session = open_session(config)
        except SessionError as exc:
            print(f"stare router: {exc}", file=sys.stderr)
            return 1
        with session:
            endpoints = _locators(session, zenoh) or list(config.listen)
            for endpoint in endpoints:
                print(f"listening on {endpoint}", file=out, flush=True)
            log.info("router %s up; Ctrl-C or SIGTERM to stop", session.zid())
            while not stop.wait(0.2):
                pass
            log.info("router %s stopping", session.zid())
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return 0


def _locators(session: Any, zenoh: Any) -> list[str]:
    """The endpoints the router really listens on (ports resolved), from its admin space;
    [] if that is not available."""
    try:
        replies = session.get(f"@/{session.zid()}/router", timeout=1.0)
        for reply in replies:
            if reply.ok is not None:
                return [str(x) for x in json.loads(reply.ok.payload.to_string())["locators"]]
    except (zenoh.ZError, ValueError, KeyError, TypeError) as exc:
        log.debug("no locators from the admin space: %s", exc)
    return []


if __name__ == "__main__":
    sys.exit(main(config_or_exit(RouterConfig, prog="python -m stare.services.router")))
