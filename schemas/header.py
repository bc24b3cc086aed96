"""The header every message carries: the wire-format version and the `Origin` stamp.

`Message` is the base of every top-level message type; see ``stare.schemas.messages`` for
the conventions all of them follow.
"""

from __future__ import annotations

from typing import Annotated, ClassVar

from msgspec import Meta, Struct

from stare.schemas.types import Count, Label, TimeNs

SCHEMA_VERSION = 1


class Origin(Struct, frozen=True, forbid_unknown_fields=True, array_like=True):
    """The message header: ``publisher`` (``service/instance``) numbers what it sends.

    ``seq`` counts 0, 1, 2... per publisher and stream, a stream being the key with its
    track chunk as a wildcard (`stare.schemas.keys.stream`: every ``belief/{track}`` of a
    camera is one stream, so a track whose every message was lost is still a gap).
    ``epoch`` names the publisher process's incarnation (its start time, ns): a restart is
    a new epoch whose ``seq`` starts again at 0, never a number going back. Sent as a
    three-element array (about 30 bytes).
    """

    publisher: Label
    epoch: TimeNs
    seq: Count


class Message(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base of every top-level message: the wire-format version and the `Origin` header."""

    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    schema: Annotated[int, Meta(ge=1, le=SCHEMA_VERSION)] = SCHEMA_VERSION
    origin: Origin | None = None
