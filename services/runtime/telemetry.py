"""`Telemetry`, the part of `Service` that says how it is doing: heartbeats, stats, and
the end-to-end accounting of what it sends and receives (`stare.services.runtime.accounting`).

A mixin of `stare.services.runtime.service.Service`, split from it so that each module
reads in one sitting; it uses the service's session, lock, counters, stamper and ledger.
"""

from __future__ import annotations

import logging
import os
import time

import msgspec
import zenoh

from stare.schemas import codec, keys
from stare.schemas.messages import Heartbeat, Message, Origin, ServiceStats


class Telemetry:
    """Heartbeats, stats and accounting of a `Service` (see the module docstring)."""

    def account(self, key: str, origin: Origin | None, step: int | None = None) -> int:
        """The `Ledger` check of one message received on ``key`` (done for every
        subscription; the recorder, which reads raw samples, calls it itself); a gap is
        logged, rate-limited. The number of messages found missing before it."""
        stream = keys.stream(key)
        with self._lock:
            missing = self.ledger.check(stream, origin, step)
        if missing:
            self._limited((stream, "gap"), logging.ERROR,
                          "%s/%s: MISSED %d message(s) of %s from %s (seq %d..%d, before "
                          "step %s): resynchronised on the next one", self.name,
                          self.instance, missing, stream, origin.publisher,
                          origin.seq - missing, origin.seq - 1, step)
        return missing

    def refuse(self, key: str, msg: Message, reason: str, why: str = "") -> None:
        """Count ``msg`` (received on ``key``) as refused for ``reason`` (a handler would
        not take it: a step far off its stream's clock, a foreign source), per publisher
        in `ServiceStats.losses`; logged with ``why``, rate-limited per stream and reason."""
        stream = keys.stream(key)
        step = getattr(msg, "step", None)
        with self._lock:
            self.ledger.refuse(stream, msg.origin, reason, step)
        who = msg.origin.publisher if msg.origin is not None else "a publisher without origin"
        self._limited((stream, reason), logging.WARNING, "%s/%s: refused a message of %s "
                      "from %s (%s, step %s)%s", self.name, self.instance, stream, who,
                      reason, step, f": {why}" if why else "")

    def stamp(self, key: str, msg: Message) -> Message:
        """``msg`` with this publisher's next `Origin` for ``key``'s stream, for a message
        sent by other means than `publish` (the ingest's shared-memory frames)."""
        return self._stamped(keys.stream(key), msg)

    def _stamped(self, stream: str, msg: Message) -> Message:
        """``msg`` with this publisher's next `Origin` for ``stream``, set in place (a
        frozen Struct's copy would run its checks again: 3 us against 0.1 us)."""
        msgspec.structs.force_setattr(msg, "origin", self.stamper.stamp(stream))
        return msg

    def _publish_heartbeat(self) -> None:
        self._put(self._heartbeat_key, Heartbeat(
            service=self.name, instance=self.instance, t_ns=time.time_ns(), pid=os.getpid(),
            step=self.last_step))

    def stats(self, final: bool = False) -> ServiceStats:
        """A snapshot of the counters, as published (``final``: the last, at close)."""
        p50, p99 = self._latency.percentiles()
        with self._lock:
            extra = {k: float(v) for k, v in self.extra.items()}
            counts = (self.received, self.published, self.decode_errors, self.dropped)
            ledger = self.ledger
            losses, loss_streams = ledger.losses()
            sequenced, unsequenced = ledger.sequenced, ledger.unsequenced
            seen = ledger.seen()
        extra["queued"] = float(len(self._inbox))
        return ServiceStats(
            camera_id=self.config.camera, service=self.name, instance=self.instance,
            t_ns=time.time_ns(), uptime_s=time.monotonic() - self._started,
            received=counts[0], published=counts[1], decode_errors=counts[2],
            dropped=counts[3], last_step=self.last_step, latency_ms_p50=p50,
            latency_ms_p99=p99, extra=extra, sequenced=sequenced, unsequenced=unsequenced,
            losses=losses, loss_streams=loss_streams, final=final,
            sent=self.stamper.sent(), seen=seen, subscribed=self.subscribed[:256])

    def _publish_stats(self) -> None:
        self._put(self._stats_key, self.stats())

    def _publish_final_stats(self) -> None:
        """The last counters, the ones that prove what this process received: reliably and
        at once (periodic stats are best effort, batched, and a put just before the
        session closes may not leave)."""
        msg = self._stamped(self._stats_key, self.stats(final=True))
        self.session.put(self._stats_key, codec.encode(msg),
                         congestion_control=zenoh.CongestionControl.BLOCK,
                         priority=zenoh.Priority.DATA_LOW, express=True)
