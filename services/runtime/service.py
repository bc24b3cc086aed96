"""`Service`: one instance on the Zenoh network (behaviour: see the
`stare.services.runtime.shell` docstring).

The class fills this module, its heartbeats, stats and accounting the mixin
`stare.services.runtime.telemetry.Telemetry`, its subscriptions and publishing the mixin
`stare.services.runtime.messaging.Messaging`; `stare.services.runtime.shell` re-exports it
with the entry points.
"""

from __future__ import annotations

import collections
import logging
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from stare.schemas import keys
from stare.schemas.messages import Message
from stare.services.runtime.accounting import Ledger, Stamper
from stare.services.runtime.config import ServiceConfig, describe
from stare.services.runtime.loop import FAULT_ENV, Fault, Inbox, LatencyWindow, RateLimitedLog
from stare.services.runtime.messaging import MAX_PUBLISHERS, Messaging  # noqa: F401
from stare.services.runtime.parts import (
    _Subscription,
    _Timer,
    _undeclare,
)
from stare.services.runtime.session import open_session
from stare.services.runtime.telemetry import Telemetry

log = logging.getLogger("stare.services.runtime")

#: The longest the loop sleeps, so a stop request is noticed within this many seconds.
_TICK_S = 0.05
#: How long a closing client waits for its router (a session still reconnecting after a
#: stall past the lease) before it sends its final stats: within the launcher's 4 s grace.
FINAL_WAIT_S = 2.0
_LOG_EVERY_S = 10.0


class Service(Messaging, Telemetry):
    """One service instance on the Zenoh network; use as a context manager.

    ``session`` may be passed in (tests, embedding): it is then not closed here.
    ``signals``: install SIGINT/SIGTERM handlers (main thread only).
    """

    def __init__(self, name: str, config: ServiceConfig, *,
                 session: zenoh.Session | None = None, signals: bool = True) -> None:
        self.name = name
        self.config = config
        self.instance = config.instance or name
        self._token_key = keys.liveliness(name, self.instance)  # validates both names
        self._heartbeat_key = keys.heartbeat(name, self.instance)
        self._stats_key = keys.stats(name, self.instance)
        self._session = session
        self._owns_session = session is None
        self._want_signals = signals
        self._old_handlers: dict[int, Any] = {}
        self._signalled = 0
        self._stop = threading.Event()
        self._inbox = Inbox()
        self._subs: list[_Subscription] = []
        # key -> (publisher, type, stream), least recently used first (see `_put`)
        self._publishers: collections.OrderedDict[
            str, tuple[Any, type[Message] | None, str]] = collections.OrderedDict()
        self._track_options: dict[keys.Kind, dict[str, Any]] = {}
        self._token: Any = None
        self._timers: list[_Timer] = []
        self._lock = threading.Lock()  # counters touched by Zenoh callback threads
        self.received = self.published = self.decode_errors = self.dropped = 0
        self.last_step: int | None = None
        self.extra: dict[str, float] = {}
        self._latency = LatencyWindow()
        self._limited = RateLimitedLog(log, _LOG_EVERY_S)
        self._started = time.monotonic()
        self._announced = False
        self._closed = False
        self._fault = Fault.from_env(name)
        self.stamper = Stamper(f"{name}/{self.instance}")
        self.ledger = Ledger()  # under self._lock
        self._lossless = tuple(getattr(config, "lossless", ()))
        #: key expressions listened to (`subscribe`, and the recorder's own), for the stats
        self.subscribed: list[str] = []

    # --- lifecycle ----------------------------------------------------------------------

    def __enter__(self) -> Service:
        try:
            if self._session is None:
                self._session = open_session(self.config)
            self._install_signals()
        except BaseException:
            self.close()
            raise
        where = self.config.endpoints
        log.info("%s/%s: session %s (%s%s)", self.name, self.instance, self._session.zid(),
                 self.config.session_mode, f", connected to {', '.join(where)}" if where else "")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the service is not open: use `with Service(...) as svc`")
        return self._session

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def stop(self) -> None:
        """Ask the loop to return (thread-safe, signal-safe)."""
        self._stop.set()

    def close(self) -> None:
        """Stop, undeclare everything, close the session if ours. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        left = self._inbox.close()
        try:
            if left:
                log.info("%s/%s: %d queued messages discarded at exit",
                         self.name, self.instance, left)
            if self._session is not None and self._announced:
                try:
                    self._await_router()
                    self._publish_final_stats()
                except Exception as exc:  # closing must go on whatever happens
                    log.warning("final stats not sent: %s", exc)
            for sub in self._subs:
                _undeclare(sub.subscriber)
            _undeclare(self._token)
            for publisher, *_ in self._publishers.values():
                _undeclare(publisher)
        finally:
            try:
                if self._owns_session and self._session is not None:
                    self._session.close()
            finally:
                self._restore_signals()

    def _await_router(self) -> None:
        """Wait (at most `FINAL_WAIT_S`) for a client session to be connected: final stats
        put while it is still reconnecting would go nowhere, and what the service received
        would not be known."""
        if self.config.session_mode != "client":
            return
        deadline = time.monotonic() + FINAL_WAIT_S
        while not any(True for _ in self.session.info.routers_zid()):
            if time.monotonic() >= deadline:
                log.warning("%s/%s: no router to send the final stats to", self.name,
                            self.instance)
                return
            time.sleep(0.05)

    def _install_signals(self) -> None:
        if not self._want_signals or threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old_handlers[sig] = signal.signal(sig, self._on_signal)

    def _restore_signals(self) -> None:
        for sig, old in self._old_handlers.items():
            signal.signal(sig, old)
        self._old_handlers.clear()

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._signalled += 1
        self._stop.set()
        if self._signalled > 1:  # the loop did not stop in time: interrupt the handler
            self._restore_signals()
            raise KeyboardInterrupt
        log.info("%s/%s: %s, stopping", self.name, self.instance, signal.Signals(signum).name)

    def _bump(self, name: str, n: float = 1) -> None:
        self.extra[name] = self.extra.get(name, 0) + n

    def progress(self, step: int) -> None:
        """Record the last step handled (done automatically for messages with ``step``)."""
        self.last_step = step
        if self._fault is not None:
            self._fault_after_step()

    def _fault_after_step(self) -> None:
        """The `Fault` test hook: block for good once the step is reached."""
        fault = self._fault
        if fault is None or fault.hang_after_step is None or self.last_step is None:
            return
        if self.last_step >= fault.hang_after_step:
            fault.fire()
            log.warning("%s/%s: %s: hanging after step %d (test hook)", self.name,
                        self.instance, FAULT_ENV, self.last_step)
            while True:  # a blocked loop: no heartbeats; only a kill ends it
                time.sleep(1.0)

    def fault_delay(self) -> None:
        """The `Fault` test hook ``delay_ms``: sleep before handling one message."""
        if self._fault is not None and self._fault.delay_s:
            time.sleep(self._fault.delay_s)

    def count(self, name: str, n: float = 1) -> None:
        """Add ``n`` to the ``extra`` counter ``name`` (sent in `ServiceStats`)."""
        with self._lock:
            self._bump(name, n)

    def every(self, interval: float, fn: Callable[[], None]) -> None:
        """Call ``fn()`` on the service thread every ``interval`` seconds."""
        if not interval > 0:
            raise ValueError(f"interval must be > 0, got {interval}")
        self._timers.append(_Timer(interval, time.monotonic() + interval, fn))

    # --- the loop -----------------------------------------------------------------------

    def run(self) -> None:
        """Handle messages and timers until `stop` (or SIGINT/SIGTERM)."""
        while not self._stop.is_set():
            self.poll(_TICK_S)

    def poll(self, timeout: float = 0.0) -> int:
        """Run due timers and handle queued messages for up to ``timeout`` seconds
        (only the ones already queued if ``timeout`` is 0); return how many."""
        if not self._announced:
            self._announce()
        self._run_timers(time.monotonic())
        handled = 0
        if timeout <= 0:  # just what is queued now
            for _ in range(len(self._inbox)):
                got = self._inbox.get(0.0)
                if got is None or self._stop.is_set():
                    break
                self._handle(got[1])
                handled += 1
            return handled
        deadline = time.monotonic() + timeout
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                break
            wait = min(deadline - now, _TICK_S, *(max(0.0, t.due - now) for t in self._timers))
            got = self._inbox.get(wait)
            if got is not None:
                self._handle(got[1])
                handled += 1
            self._run_timers(time.monotonic())
        return handled

    def _announce(self) -> None:
        self._announced = True
        self._token = self.session.liveliness().declare_token(self._token_key)
        now = time.monotonic()
        self._timers.append(_Timer(self.config.heartbeat_interval, now, self._publish_heartbeat))
        self._timers.append(_Timer(self.config.stats_interval, now, self._publish_stats))
        log.info("%s/%s: live; %s", self.name, self.instance, describe(self.config))
        log.debug("%s/%s: every setting: %s", self.name, self.instance,
                  describe(self.config, everything=True))

    def _run_timers(self, now: float) -> None:
        for timer in self._timers:
            if now >= timer.due:
                timer.due = max(timer.due + timer.interval, now)
                try:
                    timer.fn()
                except Exception:
                    self.count("timer_errors")
                    self._limited(("timer", timer.fn), logging.ERROR, "%s/%s: error in timer",
                                  self.name, self.instance, exc_info=True)

    def _handle(self, item: tuple[_Subscription, Message, float]) -> None:
        sub, msg, arrived = item
        if self._fault is not None:
            self.fault_delay()
        try:
            sub.handler(msg)
        except Exception:
            self.count("handler_errors")
            self._limited(("handler", sub.key_expr), logging.ERROR,
                          "%s/%s: handler of %s failed", self.name, self.instance,
                          sub.key_expr, exc_info=True)
            return
        step = getattr(msg, "step", None)
        if isinstance(step, int):
            self.last_step = step
        self._latency.add((time.monotonic() - arrived) * 1000.0)
        if self._fault is not None:
            self._fault_after_step()
