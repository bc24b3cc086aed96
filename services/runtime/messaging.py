"""`Messaging`, the part of `Service` that moves messages: subscriptions (decoded on
Zenoh's callback threads, queued in the service's `Inbox`, counted when dropped) and
publishing (a publisher per key, kept for the most recently used; per-track keys put
without one).

A mixin of `stare.services.runtime.service.Service`, split from it so that each module
reads in one sitting; it uses the service's session, config, inbox, lock and counters.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import zenoh

from stare.schemas import codec, keys
from stare.schemas.messages import Message
from stare.services.runtime.accounting import checked
from stare.services.runtime.parts import (
    Handler,
    _kind_name,
    _kind_of,
    _parse_key,
    _Subscription,
    _undeclare,
)
from stare.services.runtime.session import publisher_options

#: Publishers kept declared (least recently used ones are undeclared beyond this).
MAX_PUBLISHERS = 256


class Messaging:
    """Subscribing and publishing of a `Service` (see the module docstring)."""

    _publishers: Any  # the service's: key -> (publisher, type, stream), LRU order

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
