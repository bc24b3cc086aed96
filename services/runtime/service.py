"""`Service`: one instance on the Zenoh network (behaviour: see the
`stare.services.runtime.shell` docstring).

The class fills this module, its heartbeats, stats and accounting the mixin
`stare.services.runtime.telemetry.Telemetry`; `stare.services.runtime.shell` re-exports it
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

from stare.schemas import codec, keys
from stare.schemas.messages import Message
from stare.services.runtime.accounting import Ledger, Stamper, checked
from stare.services.runtime.config import ServiceConfig, describe
from stare.services.runtime.loop import FAULT_ENV, Fault, Inbox, LatencyWindow, RateLimitedLog
from stare.services.runtime.parts import (
    Handler,
    _kind_name,
    _kind_of,
    _parse_key,
    _Subscription,
    _Timer,
    _undeclare,
)
from stare.services.runtime.session import open_session, publisher_options
from stare.services.runtime.telemetry import Telemetry

log = logging.getLogger("stare.services.runtime")

#: The longest the loop sleeps, so a stop request is noticed within this many seconds.
_TICK_S = 0.05
#: Publishers kept declared (least recently used ones are undeclared beyond this).
MAX_PUBLISHERS = 256
#: How long a closing client waits for its router (a session still reconnecting after a
#: stall past the lease) before it sends its final stats: within the launcher's 4 s grace.
FINAL_WAIT_S = 2.0
_LOG_EVERY_S = 10.0


class Service(Telemetry):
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

    # --- subscriptions ------------------------------------------------------------------

    def subscribe(self, key_expr: str, handler: Handler,
                  message_type: type[Message] | None = None, *,
                  droppable: bool | None = None, queue_size: int | None = None) -> None:
        """Call ``handler(msg)`` on the service thread for every message on ``key_expr``.

        The type is ``keys.message_type_for(key_expr)`` unless given; for key expressions
        spanning several kinds (``keys.camera_all``) pass neither and each sample is
        decoded by its own key. ``droppable`` (default: from ``keys.QOS``) picks the queue
        policy and ``queue_size`` overrides ``queue_droppable``/``queue_reliable``.
        """
        kind_type, kind_droppable = _kind_of(key_expr)
        if message_type is None:
            message_type = kind_type
        elif not (isinstance(message_type, type) and issubclass(message_type, Message)):
            raise TypeError(f"expected a schemas message type, got {message_type!r}")
        if droppable is None:
            droppable = kind_droppable
        if droppable is None:
            raise ValueError(f"{key_expr!r} spans several kinds: say whether it is droppable")
        if queue_size is None:
            queue_size = (self.config.queue_droppable if droppable
                          else self.config.queue_reliable)
        sub = _Subscription(key_expr, handler, message_type,
                            self._inbox.queue(key_expr, queue_size, droppable))
        sub.subscriber = self.session.declare_subscriber(
            key_expr, lambda sample: self._on_sample(sub, sample))
        self._subs.append(sub)
        self.subscribed.append(key_expr)

    def _on_sample(self, sub: _Subscription, sample: zenoh.Sample) -> None:
        """Zenoh callback thread: decode, queue, never block, never raise."""
        arrived = time.monotonic()
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            with self._lock:
                self.received += 1
            try:
                type_ = sub.message_type or keys.message_type_for(key)
                if type_ is None:
                    raise ValueError("this key carries no messages")
                msg = codec.decode(sample.payload, type_,
                                   max_bytes=self.config.max_payload_bytes)
            except (codec.DecodeError, ValueError) as exc:
                reason = getattr(exc, "reason", "unknown_key")
                with self._lock:
                    self.decode_errors += 1
                    self._bump(f"decode_{reason}")
                self._limited((key, reason), logging.WARNING, "%s/%s: dropped payload on %s "
                              "(%s): %s", self.name, self.instance, key, reason, exc)
                return
            if checked(key):
                self.account(key, msg.origin, getattr(msg, "step", None))
            outcome = self._inbox.put(sub.queue, (sub, msg, arrived))
            if outcome == "dropped_oldest":
                with self._lock:
                    self.dropped += 1
                    self._bump(f"dropped_{_kind_name(key)}")
            elif outcome == "overflow":
                with self._lock:
                    self.dropped += 1
                    self._bump("overflow")
                self._limited((sub.key_expr, "overflow"), logging.ERROR,
                              "%s/%s: reliable queue of %s is full (%d): DROPPED a message; "
                              "the service is not keeping up", self.name, self.instance,
                              sub.key_expr, sub.queue.capacity)
        except Exception:  # an exception must not escape into Zenoh's thread
            self._limited(("callback", sub.key_expr), logging.ERROR,
                          "%s/%s: error in subscriber callback of %s", self.name,
                          self.instance, sub.key_expr, exc_info=True)

    def _bump(self, name: str, n: float = 1) -> None:
        self.extra[name] = self.extra.get(name, 0) + n

    # --- publishing ---------------------------------------------------------------------

    def publish(self, key: str, msg: Message) -> None:
        """Publish ``msg`` on ``key`` with the key's QoS; counted in ``published``.

        A publisher is declared per key on first use and kept while it is among the
        `MAX_PUBLISHERS` most recently used; per-track keys (``belief/{track}``,
        ``actions/{track}``, ``crops/{track}``) get none: every declared key expression
        stays in the router's tables for good (~2 KB each, measured), so over a long
        session with tracks coming and going the router would grow with every track
        ever seen; `zenoh.Session.put` with the same QoS leaves nothing behind. Call
        from the service thread (handlers, timers, the code around `poll`)."""
        self._put(key, msg)
        with self._lock:
            self.published += 1

    def _put(self, key: str, msg: Message) -> None:
        entry = self._publishers.get(key)
        if entry is None:
            parsed = _parse_key(key)
            if parsed is not None and "track" in parsed.fields:
                self._put_per_track(key, parsed.kind, msg)
                return
            expected = keys.message_type_for(key)
            publisher = self.session.declare_publisher(
                key, **publisher_options(key, self._lossless))
            entry = self._publishers[key] = (publisher, expected, keys.stream(key))
            while len(self._publishers) > MAX_PUBLISHERS:
                _undeclare(self._publishers.popitem(last=False)[1][0])
        else:
            self._publishers.move_to_end(key)
        publisher, expected, stream = entry
        if expected is not None and not isinstance(msg, expected):
            raise TypeError(f"{key} carries {expected.__name__}, not {type(msg).__name__}")
        publisher.put(codec.encode(self._stamped(stream, msg)))

    def _put_per_track(self, key: str, kind: keys.Kind, msg: Message) -> None:
        expected = keys.MESSAGE_TYPE[kind]
        if expected is not None and not isinstance(msg, expected):
            raise TypeError(f"{key} carries {expected.__name__}, not {type(msg).__name__}")
        options = self._track_options.get(kind)
        if options is None:
            options = publisher_options(key, self._lossless)
            options.pop("reliability")  # a put is reliable; not an option of Session.put
            self._track_options[kind] = options
        self.session.put(key, codec.encode(self._stamped(keys.stream(key), msg)), **options)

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
