"""The recorder's last act: before it stops listening, it takes in what is still on its
way to it, until the publishers' own counts say it has everything.

A recorder that fell behind (a slow disk: its lossless queues waited for room, which
held Zenoh's buffers full) still has messages in flight when the run ends: in the
router's queue to it and in its own session. Stopping the subscriptions at once would
lose that tail (reported exactly by the launcher, `stare.services.launcher.report.tail_lines`, but
lost). So on stop the recorder keeps its subscriptions and writes on while `FinalCounts`
says it is behind: some publisher whose messages it records said, in its final
`ServiceStats` (``sent``, its incarnation's ``origin.epoch``), that it sent more than
the recorder got (its ledger's ``seen``), or a service it received from (one that
declared a liveliness token during the run) has not sent its final counts yet. The wait
ends as soon as the counts prove the recording complete (an event, not a time), or when
nothing has come for ``drain_timeout`` seconds (what is still missing then is reported
as a lost tail, as before; a service killed without final counts costs that wait); the
launcher gives a recorder 15 s to stop, the other nodes 4 s.

Publishers that were never live during the run (a replayed recording's original
publishers) are not waited for: nothing more can come from them.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Sequence

from stare.schemas import codec, keys
from stare.schemas.messages import ServiceStats, StreamSeen

log = logging.getLogger("stare.services.recorder")


class FinalCounts:
    """The final ``sent`` counts of every publisher and the services live during the
    run, from two subscriptions on ``session`` declared at the recorder's start (the
    final stats of a publisher that stopped early, such as the ingest at its end of
    video, come long before the recorder's stop)."""

    def __init__(self, session, own: str) -> None:
        self._own = own  # this recorder's publisher label: never waited for
        self._lock = threading.Lock()
        self._final: dict[str, tuple[int, dict[str, int]]] = {}  # publisher -> (epoch, sent)
        self._live: set[str] = set()
        self._subs = [
            session.declare_subscriber(keys.stats_all(), self._on_stats),
            session.liveliness().declare_subscriber(keys.liveliness_all(), self._on_token,
                                                    history=True)]

    def _on_stats(self, sample) -> None:
        try:  # Zenoh's callback thread: never raise
            msg = codec.decode(sample.payload, ServiceStats)
        except Exception:
            return
        if msg.final and msg.origin is not None:
            with self._lock:
                self._final[msg.origin.publisher] = (msg.origin.epoch, dict(msg.sent))

    def _on_token(self, sample) -> None:
        try:  # Zenoh's callback thread: never raise
            parsed = keys.parse(str(sample.key_expr)).fields
            name = f"{parsed['service']}/{parsed['instance']}"
        except (ValueError, KeyError):
            return
        with self._lock:
            self._live.add(name)  # ever live: a token gone may still have its counts on the way

    def behind(self, seen: Iterable[StreamSeen], subscribed: Sequence[str]) -> list[str]:
        """``publisher stream`` of every stream the recorder is still waiting for, and
        ``publisher (final counts)`` of every service it received from whose final counts
        have not come (empty: the recording has all that was sent on what it subscribes
        to)."""
        from stare.services.pipeline import keys_intersect

        got = {(s.stream, s.publisher): s for s in seen}
        with self._lock:
            final = dict(self._final)
            live = set(self._live)
        senders = {p for _, p in got} & live
        waiting = [f"{p} (final counts)" for p in sorted(senders - set(final) - {self._own})]
        for publisher, (epoch, sent) in sorted(final.items()):
            if publisher == self._own:
                continue
            for stream, n in sorted(sent.items()):
                if not n or not any(keys_intersect(sub, stream) for sub in subscribed):
                    continue
                mine = got.get((stream, publisher))
                if mine is None or mine.epoch < epoch or (mine.epoch == epoch
                                                          and mine.next_seq < n):
                    waiting.append(f"{publisher} {stream}")
        return waiting

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # already gone with the session
                pass


def drain(recorder) -> None:
    """Write on what still comes to ``recorder`` (a `stare.services.recorder.Recorder`
    whose inbox was released) until its `FinalCounts` say nothing more is on its way, or
    nothing came for ``drain_timeout`` s while it still waited (what is missing then is
    logged, and the launcher reports it as a lost tail). Writing what came is not timed:
    a slow disk takes as long as it takes (the launcher gives a recorder a longer stop
    grace than the other nodes)."""
    counts, recorder.final_counts = recorder.final_counts, None
    if counts is None:
        return
    svc = recorder.svc
    try:
        idle_since = time.monotonic()
        waiting = counts.behind(svc.stats().seen, svc.subscribed)
        while waiting and recorder.failed is None:
            got = recorder.inbox.get(0.02)
            if got is not None:
                recorder.write(*got[1])
                idle_since = time.monotonic()
                continue
            waiting = counts.behind(svc.stats().seen, svc.subscribed)
            if waiting and time.monotonic() - idle_since > recorder.config.drain_timeout:
                log.warning("recorder: nothing came for %g s while still waiting for %s%s",
                            recorder.config.drain_timeout, ", ".join(waiting[:8]),
                            f" and {len(waiting) - 8} more" if len(waiting) > 8 else "")
                return
    finally:
        counts.close()
