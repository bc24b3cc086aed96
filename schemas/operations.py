"""Operations messages: per-service counters, what each consumer lost, and liveness.

They follow the conventions of ``stare.schemas.messages``, which re-exports them.
"""

from __future__ import annotations

from typing import Annotated

from msgspec import Meta, Struct

from stare.schemas.header import Message
from stare.schemas.types import Count, Finite, Label, Name, NonNegative, Step, Text, TimeNs


class StreamLoss(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """What one consumer missed of one publisher's stream (see `Origin`).

    ``missed``: messages never received, summed over ``gaps`` jumps in ``seq`` (those of
    a restarted publisher's new epoch included); ``joined_at``: the ``seq`` of the first
    message seen when it was above 0 (the consumer joined late, or missed the stream's
    start: those messages are in ``missed`` too); ``duplicates``: a ``seq`` at or behind
    one already seen; ``refused``: messages received but refused by the consumer, by
    reason (``future`` steps, ``behind``, a ``foreign`` source...). ``first_t_ns`` and
    ``last_t_ns`` are when the first and last of these were noticed (the consumer's
    clock); ``step`` is the step of the message that revealed the last gap, if it has one.
    """

    stream: Text
    publisher: Label
    missed: Count = 0
    gaps: Count = 0
    joined_at: Count | None = None
    duplicates: Count = 0
    refused: dict[Label, Count] = {}
    first_t_ns: TimeNs | None = None
    last_t_ns: TimeNs | None = None
    step: Step | None = None

    @property
    def lost(self) -> int:
        """Messages this consumer did not take: missed, doubled or refused."""
        return self.missed + self.duplicates + sum(self.refused.values())


class StreamSeen(Struct, frozen=True, forbid_unknown_fields=True, array_like=True):
    """How far one consumer got in one publisher's stream: ``next_seq`` is one past the
    last ``seq`` it received of that publisher's incarnation ``epoch``. Against the
    publisher's own count (`ServiceStats.sent`) it shows what never arrived at the end of
    a stream, which no later message can reveal as a gap."""

    stream: Text
    publisher: Label
    epoch: TimeNs
    next_seq: Count


class ServiceStats(Message, kw_only=True):
    """Periodic counters of one service instance; latencies are ``None`` before any sample.

    ``sequenced`` counts the messages received with an `Origin` (checked for gaps),
    ``unsequenced`` those without; ``losses`` lists every stream with anything in
    `StreamLoss.lost` (the first 64 by size; ``loss_streams`` says how many there are).
    ``final`` marks the last stats of a process, sent as it stops cleanly: the counts that
    prove what it received. ``sent`` is what this process published per stream (this
    epoch, data streams only), ``seen`` how far it got in each stream it received, and
    ``subscribed`` the key expressions it listens to: together they show a stream's lost
    tail (`stare.services.launcher.report`).
    """

    camera_id: Name
    service: Name
    instance: Name
    t_ns: TimeNs
    uptime_s: NonNegative
    received: Count = 0
    published: Count = 0
    decode_errors: Count = 0
    dropped: Count = 0
    last_step: Step | None = None
    latency_ms_p50: NonNegative | None = None
    latency_ms_p99: NonNegative | None = None
    extra: dict[Label, Finite] = {}
    sequenced: Count = 0
    unsequenced: Count = 0
    losses: Annotated[list[StreamLoss], Meta(max_length=64)] = []
    loss_streams: Count = 0
    final: bool = False
    sent: dict[Text, Count] = {}
    seen: Annotated[list[StreamSeen], Meta(max_length=256)] = []
    subscribed: Annotated[list[Text], Meta(max_length=256)] = []

    def __post_init__(self):
        p50, p99 = self.latency_ms_p50, self.latency_ms_p99
        if p50 is not None and p99 is not None and p99 < p50:
            raise ValueError(f"latency_ms_p99 {p99} < latency_ms_p50 {p50}")


class Heartbeat(Message, kw_only=True):
    """Liveness and progress: ``step`` is the last step handled (``None`` before the first)."""

    service: Name
    instance: Name
    t_ns: TimeNs
    pid: Count
    step: Step | None = None
