"""Every message exchanged over Zenoh, defined once.

Each message is a frozen msgspec Struct sent as a msgpack map (see ``stare.schemas.codec``).
Conventions:

* ``t_ns`` is the publish time (UNIX epoch, ns); ``step`` the attention-loop step; every
  message names its ``camera_id`` (and ``track_id`` when it concerns one person) so one
  step can be traced from the source to the final result.
* Units and frames are in field names: ``*_px`` full-frame pixels, ``*_bits`` entropies in
  bits, ``*_log_*``/``log_*`` natural logs (``None`` = -inf), ``*_ms``, ``*_s``.
* ``schema`` is the wire-format version, the same for all types (``SCHEMA_VERSION``). A
  reader rejects a message from a newer writer: decoding raises ``DecodeError``, and the
  service counts it in ``ServiceStats.decode_errors`` and drops it.
* Ranges are checked by msgspec on decode (see ``stare.schemas.types``); relations between fields
  (equal lengths, unique ids, sums to one) by ``__post_init__``, which runs both when a
  message is built and when it is decoded.
* Entropies and mutual information are >= 0: producers clamp round-off (``max(0.0, x)``).
* ``origin`` is the header the publishing service stamps on every message (`Origin`): who
  sent it, which incarnation of that process, and its number in that publisher's stream,
  so that every consumer can count what it missed (`stare.services.runtime.accounting`).
  It is None only for messages built outside a service (tests, files written by tools).

The types live in modules by subject (`stare.schemas.header`, `stare.schemas.attention_loop`,
`stare.schemas.pixels`, `stare.schemas.operations`); every one is importable from here.
"""

from __future__ import annotations

from stare.schemas.attention_loop import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    CandidateScore,
    StepTracks,
    TrackBox,
    TrackEnded,
)
from stare.schemas.header import SCHEMA_VERSION, Message, Origin
from stare.schemas.operations import Heartbeat, ServiceStats, StreamLoss, StreamSeen
from stare.schemas.pixels import Image, ImageEncoding

__all__ = [
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ActionLikelihoods",
    "ActivityBelief",
    "AttentionDecision",
    "BeliefsDone",
    "CandidateScore",
    "Heartbeat",
    "Image",
    "ImageEncoding",
    "Message",
    "Origin",
    "ServiceStats",
    "StepTracks",
    "StreamLoss",
    "StreamSeen",
    "TrackBox",
    "TrackEnded",
]


#: Every top-level message type, in the order the loop produces them.
MESSAGE_TYPES: tuple[type[Message], ...] = (
    StepTracks,
    AttentionDecision,
    ActionLikelihoods,
    ActivityBelief,
    BeliefsDone,
    TrackEnded,
    Image,
    ServiceStats,
    Heartbeat,
)
