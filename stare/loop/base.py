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
