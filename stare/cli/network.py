"""``stare router`` and ``stare status``: the Zenoh side of the services.

::

    stare router [--listen tcp/127.0.0.1:7447 ...] [--config FILE.yaml]
    stare status [--connect tcp/127.0.0.1:7447 ...] [--timeout S] [--json]

``status`` lists the live services (their liveliness tokens) with the step of their
latest heartbeat and its age; exit status 0, or 1 with a one-line reason when no router
is reachable, 2 for bad settings. zenoh is imported only when a command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import dataclass
from typing import ClassVar

from stare.services.router import RouterConfig
from stare.services.runtime.config import (
    DEFAULT_ROUTER,
    ConfigError,
    SessionConfig,
    add_config_arguments,
    config_from_args,
    setting,
)


@dataclass(frozen=True, kw_only=True)
class StatusConfig(SessionConfig):
    """`stare status`: a short-lived client of the router."""

    FIXED: ClassVar[frozenset[str]] = frozenset({"mode", "listen"})

    connect: tuple[str, ...] = setting((DEFAULT_ROUTER,), "the router to ask (repeatable)")
    connect_timeout: float = setting(
        1.0, "seconds to keep trying the router before giving up", min=0.0, max=600.0)
    timeout: float = setting(
        1.5, "seconds to wait for liveliness replies and heartbeats", min=0.1, max=600.0)
    log_level: str = setting("warning", "Python log level",
                             choices=("debug", "info", "warning", "error", "critical"))
    wait_for: tuple[str, ...] = setting(
        (), "wait until a service of this name is live, with a heartbeat (repeatable); "
            "exit 1 if one is not within --wait-timeout")
    wait_timeout: float = setting(
        30.0, "seconds --wait-for waits", min=0.0, max=3600.0)


# --- stare router -----------------------------------------------------------------------


def add_router_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, RouterConfig)


def run_router(args: argparse.Namespace) -> int:
    """Run the embedded Zenoh router (loopback tcp/127.0.0.1:7447 by default)."""
    try:
        config = config_from_args(RouterConfig, args)
    except ConfigError as exc:
        print(f"stare router: error: {exc}", file=sys.stderr)
        return 2
    from stare.services import router

    return router.main(config)


# --- stare status -----------------------------------------------------------------------


def add_status_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, StatusConfig)
    parser.add_argument("--json", action="store_true", help="print a JSON list instead")


def run_status(args: argparse.Namespace) -> int:
    """List live services with their latest heartbeat step and age."""
    try:
        config = config_from_args(StatusConfig, args)
    except ConfigError as exc:
        print(f"stare status: error: {exc}", file=sys.stderr)
        return 2
    from stare.services.runtime.session import SessionError, open_session
    from stare.services.runtime.shell import configure_logging

    configure_logging(config.log_level)
    try:
        session = open_session(config)
    except SessionError as exc:
        print(f"stare status: {exc}", file=sys.stderr)
        return 1
    with session:
        rows = live_services(session, config.timeout)
        deadline = time.monotonic() + config.wait_timeout
        while _missing(rows, config.wait_for) and time.monotonic() < deadline:
            rows = live_services(session, config.timeout)
    if args.json:
        print(json.dumps(rows, indent=1))
    elif not rows:
        print(f"no live services (asked {', '.join(config.connect) or 'the local network'})")
    else:
        print(_table(rows))
    missing = _missing(rows, config.wait_for)
    if missing:
        print(f"stare status: not live after {config.wait_timeout:g} s: {', '.join(missing)}",
              file=sys.stderr)
        return 1
    return 0


def _missing(rows: list[dict], wanted: tuple[str, ...]) -> list[str]:
    """The ``wanted`` services with no live instance that has sent a heartbeat."""
    beating = {r["service"] for r in rows if r["heartbeat_age_s"] is not None}
    return [name for name in wanted if name not in beating]


def live_services(session, timeout: float) -> list[dict]:
    """One dict per liveliness token: service, instance, step, pid and heartbeat_age_s
    (None when no heartbeat arrived within ``timeout``), sorted by service and instance."""
    import zenoh

    from stare.schemas import codec, keys
    from stare.schemas.messages import Heartbeat

    beats: dict[tuple[str, str], Heartbeat] = {}
    lock = threading.Lock()

    def on_beat(sample: zenoh.Sample) -> None:
        try:
            beat = codec.decode(sample.payload, Heartbeat)
        except codec.DecodeError:
            return
        with lock:
            beats[(beat.service, beat.instance)] = beat

    deadline = time.monotonic() + timeout
    subscriber = session.declare_subscriber(keys.heartbeat_all(), on_beat)
    try:
        live: set[tuple[str, str]] = set()
        for reply in session.liveliness().get(keys.liveliness_all(), timeout=timeout):
            if reply.ok is None:
                continue
            try:
                fields = keys.parse(str(reply.ok.key_expr)).fields
            except ValueError:
                continue
            live.add((str(fields["service"]), str(fields["instance"])))
        while time.monotonic() < deadline:  # heartbeats come every second or so
            with lock:
                if live <= beats.keys():
                    break
            time.sleep(0.05)
    finally:
        subscriber.undeclare()
    now = time.time_ns()
    rows = []
    for service, instance in sorted(live):
        beat = beats.get((service, instance))
        rows.append({
            "service": service, "instance": instance,
            "step": None if beat is None else beat.step,
            "pid": None if beat is None else beat.pid,
            "heartbeat_age_s": None if beat is None else round(max(0, now - beat.t_ns) / 1e9, 3),
        })
    return rows


def _table(rows: list[dict]) -> str:
    head = ("SERVICE", "INSTANCE", "STEP", "PID", "HEARTBEAT")
    body = [(r["service"], r["instance"], "-" if r["step"] is None else str(r["step"]),
             "-" if r["pid"] is None else str(r["pid"]),
             "none" if r["heartbeat_age_s"] is None else f"{r['heartbeat_age_s']:.1f} s ago")
            for r in rows]
    widths = [max(len(row[i]) for row in (head, *body)) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
                     for row in (head, *body))
