"""End-to-end accounting: what a consumer missed of each publisher's stream.

Every service stamps an `Origin` (publisher, epoch, seq) on what it sends
(`stare.services.runtime.service.Service.publish`); every consumer passes each message's
origin to its `Ledger`, which keeps, per (stream, publisher), the next ``seq`` it expects
and counts what does not fit:

* a ``seq`` past the expected one: a gap, ``missed`` += the difference (a consumer that
  stalled past the Zenoh lease, a router outage, a queue that overflowed upstream);
* the first message of a pair above 0: the consumer joined late (``joined_at``), the
  earlier ones are ``missed``;
* a new ``epoch``: the publisher restarted; its new stream starts at 0 and anything
  before the first one seen is ``missed``; a message of an older epoch is a duplicate;
* a ``seq`` behind the expected one that falls in a gap counted before: a late arrival
  (the old session's last bytes read after the new session's first message, say): it
  fills its place in the gap, so ``missed`` stays exactly the numbers never received;
* any other ``seq`` at or behind the last one seen: a duplicate;
* `Ledger.refuse`: a message the consumer received but would not take (a step far ahead
  or behind its stream's clock, a foreign source), counted by reason.

After a gap the ledger expects the next number after the message that revealed it: the
consumer resynchronises on what it has and goes on. The cost per message is one dict
lookup and a comparison. Service-level streams (``stare/@stats``, ``@heartbeat``) are
best-effort telemetry and are not checked (`checked`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from stare.schemas import keys
from stare.schemas.messages import Origin, StreamLoss, StreamSeen

#: (stream, publisher) pairs followed at most; more (forged publisher names) are counted
#: in ``untracked``, not followed.
MAX_STREAMS = 4096
#: Streams listed in `ServiceStats.losses` (the largest losses first).
MAX_LISTED = 64
#: Streams listed in `ServiceStats.seen` and ``sent`` (the rest are left out).
MAX_SEEN = 256
#: Gaps remembered per stream for late arrivals to fill; past this many the oldest is
#: forgotten (a message arriving late into it then counts as a duplicate: the loss is
#: overstated by that one, never hidden).
MAX_GAPS = 64
_SERVICE_LEVEL = f"{keys.PREFIX}/@"


def checked(key: str) -> bool:
    """Whether messages on ``key`` are accounted (data streams, not telemetry)."""
    return not key.startswith(_SERVICE_LEVEL)


@dataclass(eq=False, slots=True)
class _Stream:
    epoch: int
    expect: int
    missed: int = 0
    gaps: int = 0
    joined_at: int | None = None
    duplicates: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    first_t_ns: int | None = None
    last_t_ns: int | None = None
    step: int | None = None
    holes: list[list[int]] | None = None  # [lo, hi) ranges of missed seqs, oldest first

    def hole(self, lo: int, hi: int) -> None:
        """Remember the missed ``seq`` range [lo, hi)."""
        if self.holes is None:
            self.holes = []
        self.holes.append([lo, hi])
        if len(self.holes) > MAX_GAPS:
            del self.holes[0]

    def fill(self, seq: int) -> bool:
        """Whether ``seq`` was missed (it arrived late): taken out of its gap."""
        for i, (lo, hi) in enumerate(self.holes or ()):
            if lo <= seq < hi:
                if hi - lo == 1:
                    del self.holes[i]
                    self.gaps -= 1
                elif seq == lo:
                    self.holes[i][0] = seq + 1
                elif seq == hi - 1:
                    self.holes[i][1] = seq
                else:  # one gap becomes two
                    self.holes[i:i + 1] = [[lo, seq], [seq + 1, hi]]
                    self.gaps += 1
                self.missed -= 1
                if self.joined_at is not None and seq < self.joined_at:
                    self.joined_at = seq or None  # the first it has is earlier now
                return True
        return False

    def noticed(self, step: int | None) -> None:
        now = time.time_ns()
        if self.first_t_ns is None:
            self.first_t_ns = now
        self.last_t_ns = now
        if step is not None:
            self.step = step

    @property
    def lost(self) -> int:
        return self.missed + self.duplicates + sum(self.refused.values())


class Ledger:
    """Per-(stream, publisher) sequence checks of one consumer (module docstring).

    Not thread-safe: the caller holds its own lock (`Service` does)."""

    def __init__(self) -> None:
        self._streams: dict[tuple[str, str], _Stream] = {}
        self.sequenced = 0
        self.unsequenced = 0
        self.untracked = 0

    def check(self, stream: str, origin: Origin | None, step: int | None = None) -> int:
        """Account one received message of ``stream``; the number of messages found
        missing just before it (0 when it was the expected one or a duplicate)."""
        if origin is None:
            self.unsequenced += 1
            return 0
        self.sequenced += 1
        pair = (stream, origin.publisher)
        st = self._streams.get(pair)
        seq = origin.seq
        if st is None:
            if len(self._streams) >= MAX_STREAMS:
                self.untracked += 1
                return 0
            st = self._streams[pair] = _Stream(origin.epoch, seq + 1)
            if seq:
                st.joined_at, st.missed, st.gaps = seq, seq, 1
                st.hole(0, seq)
                st.noticed(step)
            return seq
        if origin.epoch != st.epoch:
            if origin.epoch < st.epoch:  # a straggler of an earlier incarnation
                st.duplicates += 1
                st.noticed(None)
                return 0
            st.epoch, st.expect = origin.epoch, 0  # restarted: a stream of its own
            st.holes = None  # the old epoch's gaps stay counted; they cannot be filled now
        if seq == st.expect:
            st.expect = seq + 1
            return 0
        if seq < st.expect:
            if not st.fill(seq):
                st.duplicates += 1
                st.noticed(None)
            return 0
        missing = seq - st.expect
        st.missed += missing
        st.gaps += 1
        st.hole(st.expect, seq)
        st.expect = seq + 1
        st.noticed(step)
        return missing

    def refuse(self, stream: str, origin: Origin | None, reason: str,
               step: int | None = None) -> None:
        """Count a message of ``stream`` the consumer received but did not take."""
        publisher = "unknown" if origin is None else origin.publisher
        pair = (stream, publisher)
        st = self._streams.get(pair)
        if st is None:
            if len(self._streams) >= MAX_STREAMS:
                self.untracked += 1
                return
            st = self._streams[pair] = _Stream(
                0 if origin is None else origin.epoch,
                0 if origin is None else origin.seq + 1)
        st.refused[reason] = st.refused.get(reason, 0) + 1
        st.noticed(step)

    def losses(self) -> tuple[list[StreamLoss], int]:
        """(the `MAX_LISTED` streams that lost most, how many streams lost anything)."""
        lossy = [(pair, st) for pair, st in self._streams.items() if st.lost]
        lossy.sort(key=lambda item: (-item[1].lost, item[0]))
        listed = [StreamLoss(stream=s, publisher=p, missed=st.missed, gaps=st.gaps,
                             joined_at=st.joined_at, duplicates=st.duplicates,
                             refused=dict(st.refused), first_t_ns=st.first_t_ns,
                             last_t_ns=st.last_t_ns, step=st.step)
                  for (s, p), st in lossy[:MAX_LISTED]]
        return listed, len(lossy)

    def seen(self) -> list[StreamSeen]:
        """How far this consumer got in each (stream, publisher): its newest epoch."""
        return [StreamSeen(s, p, st.epoch, st.expect)
                for (s, p), st in sorted(self._streams.items())[:MAX_SEEN] if p != "unknown"]


@dataclass
class Stamper:
    """A publisher's side: the next `Origin` per stream (`stamp`)."""

    publisher: str
    epoch: int = field(default_factory=time.time_ns)
    _next: dict[str, int] = field(default_factory=dict)

    def stamp(self, stream: str) -> Origin:
        seq = self._next.get(stream, 0)
        self._next[stream] = seq + 1
        return Origin(self.publisher, self.epoch, seq)

    def sent(self) -> dict[str, int]:
        """Messages sent per data stream (telemetry left out), this epoch."""
        return {s: n for s, n in sorted(self._next.items())[:MAX_SEEN] if checked(s)}
