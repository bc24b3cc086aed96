"""What every attention-loop handler shares: the clock type, `HandlerError`, sharding and counters.

Kept apart from `stare.loop.handlers` so that `stare.loop.parser` can use it without a cycle.
"""

from __future__ import annotations

import re
from collections.abc import Callable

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


class StepClock:
    """A consumer's view of the stream's own step clock: which ``StepTracks`` steps to take.

    A step more than ``max_ahead`` past the newest one taken is refused (`check` returns
    ``"future"``): adopting it would make every later real step look late, so one forged
    or corrupted message would stall the loop. The first step is taken whatever it is (a
    consumer may join a running stream); a consumer that takes a step 0 as a new stream
    calls `restart`.
    """

    def __init__(self, max_ahead: int = 64) -> None:
        if isinstance(max_ahead, bool) or not isinstance(max_ahead, int) or max_ahead < 1:
            raise ValueError(f"max_ahead must be a positive integer, got {max_ahead!r}")
        self.max_ahead = max_ahead
        self.newest: int | None = None

    def check(self, step: int) -> str:
        """``"ok"`` (taken) or ``"future"`` (refused); a step at or behind the newest is
        ``"ok"`` here: whether it is late is the consumer's own business."""
        if self.newest is not None and step > self.newest + self.max_ahead:
            return "future"
        self.newest = step if self.newest is None else max(self.newest, step)
        return "ok"

    def restart(self) -> None:
        """The stream starts again (a step 0 after its final step): forget its clock."""
        self.newest = None
