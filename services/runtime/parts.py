"""The small records and key helpers `Service` is built from (subscriptions, timers, undeclaring).

Split from `stare.services.runtime.service` so that the class module holds the class alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from stare.schemas import keys
from stare.schemas.messages import Message
from stare.services.runtime.loop import Queue

Handler = Callable[[Any], None]


@dataclass(eq=False)
class _Subscription:
    key_expr: str
    handler: Handler
    message_type: type[Message] | None  # None: from each sample's key
    queue: Queue
    subscriber: Any = None


@dataclass(eq=False)
class _Timer:
    interval: float
    due: float
    fn: Callable[[], None]


def _kind_of(key_expr: str) -> tuple[type[Message] | None, bool | None]:
    """(message type, droppable) of a key expression built by `stare.schemas.keys`, or
    (None, None) for one spanning several kinds."""
    try:
        kind = keys.parse(key_expr).kind
    except ValueError:
        return None, None
    type_ = keys.MESSAGE_TYPE[kind]
    if type_ is None:
        raise ValueError(f"{key_expr!r} carries no messages (liveliness tokens)")
    return type_, keys.QOS[kind].droppable


def _parse_key(key: str) -> keys.ParsedKey | None:
    try:
        return keys.parse(key)
    except ValueError:
        return None


def _kind_name(key: str) -> str:
    """The kind of a sample's key (``frames``, ``stats``...), for per-kind drop counts."""
    try:
        return keys.parse(key).kind.value
    except ValueError:
        return "other"


def _undeclare(entity: Any) -> None:
    if entity is None:
        return
    try:
        entity.undeclare()
    except zenoh.ZError:  # already gone with the session
        pass
