"""The one module every service shell imports: config, session, subscriptions, stats.

A service module is::

    @dataclass(frozen=True, kw_only=True)
    class EchoConfig(ServiceConfig):
        delay_s: float = setting(0.0, "seconds to sleep per message", min=0, max=10)

    def setup(svc: Service) -> None:
        svc.subscribe(keys.tracks(svc.config.camera), lambda msg: svc.publish(..., ...))

    def main(config: EchoConfig) -> int:
        return run_service("echo", config, setup)

    if __name__ == "__main__":
        sys.exit(main(config_or_exit(EchoConfig, prog="echo")))

`Service` owns the Zenoh session (always closed, on any exit) and:

* declares the liveliness token ``keys.liveliness(service, instance)`` when its loop
  starts (after ``setup`` declared the subscriptions, so "live" means "listening");
* publishes a `Heartbeat` (last step handled) every ``heartbeat_interval`` from the loop
  itself, so heartbeats stop when the loop is stuck even though the token stays;
* publishes `ServiceStats` every ``stats_interval`` (and once more on close): received
  (every sample delivered, good or bad), published (by `Service.publish`; heartbeats and
  stats are not counted), decode_errors, dropped (queue drops), last_step, latency
  p50/p99, and ``extra``: ``decode_<reason>`` per `codec.DecodeError` reason,
  ``dropped_<kind>`` per kind of key (droppable queues), ``overflow`` (reliable queue
  full), ``handler_errors``, ``timer_errors``, ``queued``
  (current depth) and the service's own `Service.count` counters;
* turns SIGINT/SIGTERM into a clean stop (a second signal interrupts a stuck handler).

Test hook, for fault-injection tests only: ``STARE_FAULT=SERVICE:FAULT[@ONCE_FILE]``
(see `Fault`) makes the service named SERVICE misbehave on purpose: ``hang_after_step:N``
blocks its loop for good once it has handled step N (alive, token declared, but no more
heartbeats: what the launcher's hang watch must catch); ``delay_ms:D`` sleeps D ms before
each message is handled (a slow subscriber, for back-pressure tests). Unset, it costs
nothing; nothing in the project sets it outside tests.

Subscriptions decode in the Zenoh callback and hand the message to a bounded queue (see
`stare.services.runtime.loop` for the drop policy); handlers run on the service thread, one at
a time, in arrival order. A payload that does not decode is counted, logged (rate-limited
per key and reason) and dropped. Latency is measured from a sample's arrival in the
callback to the end of its handler (queueing plus handling), over the last 1024 samples.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable

import zenoh

from stare.services.runtime.config import (
    ConfigError,
    ServiceConfig,
    SessionConfig,
    config_or_exit,
    load_config,
    setting,
)

# `Service` and its parts live in sibling modules; this module stays the entry point.
from stare.services.runtime.parts import Handler as Handler
from stare.services.runtime.service import MAX_PUBLISHERS as MAX_PUBLISHERS
from stare.services.runtime.service import Service, log
from stare.services.runtime.session import SessionError, open_session

__all__ = [
    "ConfigError", "Service", "ServiceConfig", "SessionConfig", "SessionError",
    "config_or_exit", "configure_logging", "load_config", "open_session", "run_service",
    "setting",
]


#: zenoh logs its whole session config, the usrpwd password included, at debug level
#: under this target (zenoh 1.10, checked by tests/test_secret_logs.py).
CONFIG_LOG_TARGET = "zenoh::api::session"


def capped_rust_log(value: str) -> str:
    """``RUST_LOG`` with `CONFIG_LOG_TARGET` held at info, whatever else it asks for.

    EnvFilter picks the most specific directive whose target is a prefix of an event's
    target, so an appended ``zenoh::api::session=info`` outranks ``debug``, ``zenoh=trace``
    and the like; a directive for that very target, or one with span filters (``[...]``,
    which match by span rather than target), is dropped so nothing can outrank it."""
    kept = []
    for directive in filter(None, (d.strip() for d in value.split(","))):
        target = directive.split("=", 1)[0].strip()
        if "[" in directive or target.startswith(CONFIG_LOG_TARGET):
            continue
        kept.append(directive)
    return ",".join([*kept, f"{CONFIG_LOG_TARGET}=info"])


def configure_logging(level: str = "info") -> None:
    """Python logs to stderr at ``level``; zenoh's own logs only if RUST_LOG is set, and
    never its config dump (`capped_rust_log`: the password would be in it)."""
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    if os.environ.get("RUST_LOG", "").strip():
        os.environ["RUST_LOG"] = capped_rust_log(os.environ["RUST_LOG"])
        zenoh.try_init_log_from_env()


def run_program(name: str, config: ServiceConfig, body: Callable[[Service], int]) -> int:
    """``with Service(name, config) as svc: return body(svc)`` for services that drive their
    own loop (sources, replay); the exit status: ``body``'s, 1 if no session, 2 on bad
    input (OSError, ValueError: logged, no traceback), 130 if interrupted."""
    configure_logging(config.log_level)
    try:
        with Service(name, config) as svc:
            return int(body(svc))
    except SessionError as exc:
        log.error("%s: %s", name, exc)
        return 1
    except (OSError, ValueError) as exc:
        log.error("%s: %s", name, exc)
        return 2
    except KeyboardInterrupt:
        return 130


def run_service(name: str, config: ServiceConfig, setup: Callable[[Service], None]) -> int:
    """``with Service(name, config) as svc: setup(svc); svc.run()``; the exit status:
    0 after a clean stop (SIGINT/SIGTERM included), 1 if no session, 130 if interrupted."""
    configure_logging(config.log_level)
    try:
        with Service(name, config) as svc:
            setup(svc)
            svc.run()
    except SessionError as exc:
        log.error("%s: %s", name, exc)
        return 1
    except KeyboardInterrupt:
        return 130
    return 0
