"""Every Zenoh key expression, built in one place: no service formats a key itself.

Per-camera data lives under ``stare/{camera}/...``; service-level topics under chunks
starting with ``@`` (``stare/@stats``, ``stare/@heartbeat``, ``stare/@live``). Zenoh treats
``@`` chunks as verbatim: wildcards never match them, so ``stare/*/tracks`` or ``stare/**``
cannot pick up service topics, and because names cannot contain ``@`` no camera can
collide with them. A recorder that wants everything subscribes to each of `everything()`.

``parse(key)`` inverts every builder (including the wildcard ones), ``message_type_for``
names the Struct sent on a key, and ``QOS`` says how each kind is to be published.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal, NamedTuple

from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    Heartbeat,
    Image,
    Message,
    ServiceStats,
    StepTracks,
    TrackEnded,
)
from stare.schemas.types import NAME_MAX_LENGTH, NAME_PATTERN

PREFIX = "stare"
#: The wildcard chunk that the ``*_all`` builders put in place of one name or track id.
ANY = "*"

_NAME = re.compile(NAME_PATTERN)
_TRACK = re.compile(r"^(0|[1-9][0-9]*)$")


class Kind(StrEnum):
    TRACKS = "tracks"
    ATTENTION = "attention"
    ACTIONS = "actions"
    BELIEF = "belief"
    TRACK_ENDED = "track_ended"
    BELIEFS_DONE = "beliefs_done"
    FRAMES = "frames"
    PREVIEW = "preview"
    CROPS = "crops"
    STATS = "stats"
    HEARTBEAT = "heartbeat"
    LIVELINESS = "liveliness"


# Layout of each kind after the prefix: literal chunks, or {camera}, {track}, {service},
# {instance} fields. Builders and the parser both read this table.
_LAYOUT: dict[Kind, tuple[str, ...]] = {
    Kind.TRACKS: ("{camera}", "tracks"),
    Kind.ATTENTION: ("{camera}", "attention"),
    Kind.ACTIONS: ("{camera}", "actions", "{track}"),
    Kind.BELIEF: ("{camera}", "belief", "{track}"),
    Kind.TRACK_ENDED: ("{camera}", "ended"),
    Kind.BELIEFS_DONE: ("{camera}", "beliefs-done"),
    Kind.FRAMES: ("{camera}", "frames"),
    Kind.PREVIEW: ("{camera}", "preview"),
    Kind.CROPS: ("{camera}", "crops", "{track}"),
    Kind.STATS: ("@stats", "{service}", "{instance}"),
    Kind.HEARTBEAT: ("@heartbeat", "{service}", "{instance}"),
    Kind.LIVELINESS: ("@live", "{service}", "{instance}"),
}
# Fields that a wildcard builder may fill with ANY.
_WILDCARDABLE = {"{track}", "{service}", "{instance}"}


def _name(what: str, value: str) -> str:
    if (
        not isinstance(value, str)
        or len(value) > NAME_MAX_LENGTH
        or not _NAME.fullmatch(value)
    ):
        raise ValueError(
            f"bad {what} {value!r}: must be 1-{NAME_MAX_LENGTH} characters of [A-Za-z0-9_-]"
        )
    return value


def _track(value: int) -> str:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"bad track id {value!r}: must be a non-negative int")
    return str(value)


def _key(*chunks: str) -> str:
    return "/".join((PREFIX, *chunks))


# --- per-camera data --------------------------------------------------------------------


def tracks(camera: str) -> str:
    """`StepTracks` of a camera, one per step."""
    return _key(_name("camera id", camera), "tracks")


def attention(camera: str) -> str:
    """`AttentionDecision` of a camera, one per step."""
    return _key(_name("camera id", camera), "attention")


def actions(camera: str, track: int) -> str:
    """`ActionLikelihoods` of one track."""
    return _key(_name("camera id", camera), "actions", _track(track))


def actions_all(camera: str) -> str:
    return _key(_name("camera id", camera), "actions", ANY)


def belief(camera: str, track: int) -> str:
    """`ActivityBelief` of one track."""
    return _key(_name("camera id", camera), "belief", _track(track))


def belief_all(camera: str) -> str:
    return _key(_name("camera id", camera), "belief", ANY)


def track_ended(camera: str) -> str:
    """`TrackEnded` results of a camera."""
    return _key(_name("camera id", camera), "ended")


def beliefs_done(camera: str) -> str:
    """`BeliefsDone` markers of every parser shard of a camera."""
    return _key(_name("camera id", camera), "beliefs-done")


def frames(camera: str) -> str:
    """Full frames (`Image`)."""
    return _key(_name("camera id", camera), "frames")


def preview(camera: str) -> str:
    """Downscaled preview frames (`Image`)."""
    return _key(_name("camera id", camera), "preview")


def crops(camera: str, track: int) -> str:
    """Crops around one track (`Image` with ``track_id``)."""
    return _key(_name("camera id", camera), "crops", _track(track))


def crops_all(camera: str) -> str:
    return _key(_name("camera id", camera), "crops", ANY)


def camera_all(camera: str) -> str:
    """Every per-camera key of one camera."""
    return _key(_name("camera id", camera), "**")


# --- service-level ----------------------------------------------------------------------


def _service_key(tag: str, service: str, instance: str) -> str:
    return _key(tag, _name("service name", service), _name("instance name", instance))


def _service_all(tag: str, service: str | None) -> str:
    return _key(tag, ANY if service is None else _name("service name", service), ANY)


def stats(service: str, instance: str) -> str:
    """`ServiceStats` of one service instance."""
    return _service_key("@stats", service, instance)


def stats_all(service: str | None = None) -> str:
    """Stats of every instance (of one service, when given)."""
    return _service_all("@stats", service)


def heartbeat(service: str, instance: str) -> str:
    """`Heartbeat` of one service instance."""
    return _service_key("@heartbeat", service, instance)


def heartbeat_all(service: str | None = None) -> str:
    return _service_all("@heartbeat", service)


def liveliness(service: str, instance: str) -> str:
    """Liveliness token of one service instance (no payload)."""
    return _service_key("@live", service, instance)


def liveliness_all(service: str | None = None) -> str:
    return _service_all("@live", service)


def everything() -> tuple[str, ...]:
    """Key expressions that together cover every published key (liveliness excluded)."""
    return (_key("**"), stats_all(), heartbeat_all())


def kind_all(kind: Kind | str) -> str:
    """The key expression matching every key of ``kind`` on every camera, service,
    instance and track (each named chunk a wildcard), e.g. ``stare/*/frames``: what
    access-control rules are written against. Not a `parse`-able key."""
    return _key(*(ANY if c.startswith("{") else c for c in _LAYOUT[Kind(kind)]))


#: The second chunk of per-camera kinds with a ``{track}`` chunk (``actions``, ...).
_PER_TRACK = frozenset(layout[1] for layout in _LAYOUT.values() if "{track}" in layout)


def stream(key: str) -> str:
    """The stream ``key`` belongs to, what `stare.schemas.messages.Origin` numbers: the
    key itself, or for a per-track key its kind on the camera (``stare/cam0/belief/7`` ->
    ``stare/cam0/belief/*``). No validation: called for every message sent and received."""
    head, sep, last = key.rpartition("/")
    if (sep and last.isdigit() and head.rpartition("/")[2] in _PER_TRACK
            and not key.startswith(f"{PREFIX}/@")):
        return f"{head}/{ANY}"
    return key


# --- parsing ----------------------------------------------------------------------------


class ParsedKey(NamedTuple):
    """``kind`` and the named chunks: camera/service/instance as str, track as int;
    a wildcard chunk is `ANY`."""

    kind: Kind
    fields: dict[str, str | int]


def parse(key: str) -> ParsedKey:
    """Recognise a key (or wildcard key) built by this module; ValueError otherwise."""
    chunks = key.split("/") if isinstance(key, str) else []
    if len(chunks) < 2 or chunks[0] != PREFIX:
        raise ValueError(f"not a {PREFIX} key: {key!r}")
    rest = chunks[1:]
    for kind, layout in _LAYOUT.items():
        if len(layout) == len(rest):
            fields = _match(layout, rest)
            if fields is not None:
                return ParsedKey(kind, fields)
    raise ValueError(f"unrecognised {PREFIX} key: {key!r}")


def _match(layout: tuple[str, ...], chunks: list[str]) -> dict[str, str | int] | None:
    fields: dict[str, str | int] = {}
    for pattern, chunk in zip(layout, chunks, strict=True):
        if not pattern.startswith("{"):
            if chunk != pattern:
                return None
        elif chunk == ANY and pattern in _WILDCARDABLE:
            fields[pattern[1:-1]] = ANY
        elif pattern == "{track}":
            if not _TRACK.fullmatch(chunk):
                return None
            fields["track"] = int(chunk)
        elif len(chunk) <= NAME_MAX_LENGTH and _NAME.fullmatch(chunk):
            fields[pattern[1:-1]] = chunk
        else:
            return None
    return fields


MESSAGE_TYPE: dict[Kind, type[Message] | None] = {
    Kind.TRACKS: StepTracks,
    Kind.ATTENTION: AttentionDecision,
    Kind.ACTIONS: ActionLikelihoods,
    Kind.BELIEF: ActivityBelief,
    Kind.TRACK_ENDED: TrackEnded,
    Kind.BELIEFS_DONE: BeliefsDone,
    Kind.FRAMES: Image,
    Kind.PREVIEW: Image,
    Kind.CROPS: Image,
    Kind.STATS: ServiceStats,
    Kind.HEARTBEAT: Heartbeat,
    Kind.LIVELINESS: None,  # liveliness tokens carry no payload
}


def message_type_for(key: str) -> type[Message] | None:
    """The Struct published on ``key`` (None for liveliness tokens); ValueError if unknown."""
    return MESSAGE_TYPE[parse(key).kind]


# --- quality of service -----------------------------------------------------------------

#: zenoh.Priority member names, lower-cased (the runtime maps ``priority.upper()``).
Priority = Literal[
    "real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low",
    "background",
]


@dataclass(frozen=True)
class Qos:
    """How to publish one kind. ``droppable`` bulk data uses CongestionControl.DROP (a slow
    subscriber loses samples); the rest blocks instead. ``express`` skips batching."""

    reliable: bool
    priority: Priority
    droppable: bool
    express: bool = False

    @property
    def congestion_control(self) -> Literal["drop", "block"]:
        return "drop" if self.droppable else "block"


_LOOP = Qos(reliable=True, priority="interactive_high", droppable=False)
_LOOP_EXPRESS = Qos(reliable=True, priority="interactive_high", droppable=False, express=True)

QOS: dict[Kind, Qos] = {
    Kind.TRACKS: _LOOP,
    Kind.ATTENTION: _LOOP_EXPRESS,
    Kind.ACTIONS: _LOOP,
    Kind.BELIEF: _LOOP,
    Kind.BELIEFS_DONE: _LOOP_EXPRESS,
    Kind.TRACK_ENDED: Qos(reliable=True, priority="interactive_low", droppable=False),
    Kind.CROPS: Qos(reliable=False, priority="data_high", droppable=True),
    Kind.FRAMES: Qos(reliable=False, priority="data", droppable=True),
    Kind.PREVIEW: Qos(reliable=False, priority="data_low", droppable=True),
    Kind.STATS: Qos(reliable=False, priority="data_low", droppable=True),
    Kind.HEARTBEAT: Qos(reliable=False, priority="data_low", droppable=True),
    # Liveliness tokens are not published samples; listed so every kind has an entry.
    Kind.LIVELINESS: Qos(reliable=True, priority="interactive_low", droppable=False),
}


def qos_for(key: str) -> Qos:
    return QOS[parse(key).kind]
