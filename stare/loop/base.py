"""What every attention-loop handler shares: the clock type, `HandlerError`, sharding and counters.

Kept apart from `stare.loop.handlers` so that `stare.loop.parser` can use it without a cycle.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Hashable

Clock = Callable[[], int]


class HandlerError(RuntimeError):
    """A handler was driven out of the loop order (see the module docstring)."""


def shard_of(track_id: int, n_shards: int) -> int:
    """The parser shard that owns ``track_id``: ``track_id % n_shards``."""
    return int(track_id) % int(n_shards)


_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def camera_id_for(name: str) -> str:
    """A key-safe camera id from a clip name (``[A-Za-z0-9_-]``, at most 64 characters)."""
    safe = _UNSAFE.sub("_", name).strip("_")[:64]
    return safe or "camera"


class _Counters:
    def __init__(self) -> None:
        self.received = 0
        self.published = 0
        self.dropped = 0
        self.last_step: int | None = None

    def as_dict(self) -> dict[str, int | None]:
        return {"received": self.received, "published": self.published,
                "dropped": self.dropped, "last_step": self.last_step}


def seq_of(msg: object) -> int | None:
    """The sequence number of a message's ``origin`` header, None when it has none."""
    origin = getattr(msg, "origin", None)
    return None if origin is None else origin.seq


def source_of(msg: object) -> tuple[str, int] | None:
    """The identity of a message's source: (publisher, epoch) of its ``origin`` header, or
    None when it has none (see `stare.schemas.messages.Origin`)."""
    origin = getattr(msg, "origin", None)
    return None if origin is None else (origin.publisher, origin.epoch)


class StepClock:
    """A consumer's view of the stream's own step clock: which ``StepTracks`` steps to take.

    `take` says what to do with one ``StepTracks``, from its step, its ``start`` and
    ``final`` flags and its source's identity (the publisher and epoch of its `Origin`,
    None when it has none):

    * ``"ok"``: take it. The first step is taken whatever it is (a consumer may join a
      running stream), and its source becomes the stream's;
    * ``"new"``: a new stream starts: the message says so (``start``; a restart is
      never inferred from a step number, not even a step 0 after the final step): forget
      the old one, fresh state; its source becomes the stream's;
    * ``"future"``: more than ``max_ahead`` past the newest step taken: refused, since
      adopting it would make every later real step look late (one forged or corrupted
      message would stall the loop), unless its sequence number ``seq`` (its `Origin`'s)
      shows that the stream's own source really sent that many messages since (a
      consumer back from a long stall: one ``StepTracks`` per step, so a jump of ``d``
      steps comes with at least ``d`` numbers): that is taken, ``"ok"``;
    * ``"behind"``: more than ``max_ahead`` behind the newest: refused (a stray step 0
      mid-stream must not wipe every belief: a restart is said with ``start``);
    * ``"foreign"``: from another source than the stream's, without ``start``: refused.

    A step within ``max_ahead`` at or behind the newest is ``"ok"`` here: whether it is
    late is the consumer's own business.
    """

    def __init__(self, max_ahead: int = 64) -> None:
        if isinstance(max_ahead, bool) or not isinstance(max_ahead, int) or max_ahead < 1:
            raise ValueError(f"max_ahead must be a positive integer, got {max_ahead!r}")
        self.max_ahead = max_ahead
        self.newest: int | None = None
        self.newest_seq: int | None = None  # the sequence number of the newest step's
        self.source: Hashable | None = None
        self.ended = False

    def take(self, step: int, *, start: bool = False, final: bool = False,
             source: Hashable | None = None, seq: int | None = None) -> str:
        """The verdict on one ``StepTracks`` (see the class docstring)."""
        if start or self.newest is None:
            verdict = "ok" if self.newest is None else "new"
            self.newest, self.newest_seq, self.source, self.ended = step, seq, source, final
            return verdict
        if source != self.source:
            return "foreign"
        if step > self.newest + self.max_ahead and not (
                source is not None and seq is not None and self.newest_seq is not None
                and seq - self.newest_seq >= step - self.newest):
            return "future"
        if step + self.max_ahead < self.newest:
            return "behind"
        if step >= self.newest:
            self.newest, self.newest_seq = step, seq
        self.ended = self.ended or final
        return "ok"

    def check(self, step: int) -> str:
        """``"ok"`` or ``"future"`` for a step of the current source (no flags)."""
        return "future" if self.take(step, source=self.source) == "future" else "ok"

    def restart(self) -> None:
        """Forget the stream's clock (the next step is taken as the first)."""
        self.newest = None
        self.newest_seq = None
        self.source = None
        self.ended = False
