"""VIRAT Release 2.0 annotation records: the file formats, the record types and issues.

One VIRAT clip is annotated by up to three space-separated text files sharing a
prefix (for example ``.../VIRAT_S_000004``):

``<prefix>.viratdata.objects.txt``
    one line per object and frame: object id, object duration, current frame,
    bbox left x, top y, width, height (pixels), object type
    (1 person, 2 car, 3 vehicle, 4 object, 5 bike).
``<prefix>.viratdata.events.txt``
    one line per event and frame: event id, event type, duration, start frame,
    end frame, current frame, bbox left x, top y, width, height.
``<prefix>.viratdata.mapping.txt``
    one line per event: event id, event type, duration, start frame, end frame,
    number of involved objects, then one 0/1 flag per object id: flag ``i``
    (counting from 0) says whether the object with id ``i`` takes part.

Frames are 0-based and intervals in the files are inclusive (``duration ==
end - start + 1``). Lines may end in LF, CRLF or CR; blank lines are ignored.

Each record type checks its fields on construction. Parsing, reading and
formatting the files are in `stare.virat.text`, the checks of records against each
other in `stare.virat.checks`, and clips (`load_clip`, `Clip`, `write_clip`) in
`stare.virat`, which re-exports everything public here.
"""

from __future__ import annotations

import errno
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from types import MappingProxyType
from typing import Generic, NamedTuple, TypeVar

from stare._integers import checked_int

__all__ = [
    "ACTIVITIES",
    "COLLECTION",
    "DELIVERY",
    "EVENTS_SUFFIX",
    "EVENT_SYMBOLS",
    "MAPPING_SUFFIX",
    "MAX_VALUE",
    "OBJECTS_SUFFIX",
    "OTHER",
    "TERMINALS",
    "WANDER",
    "AnnotationFileNotFoundError",
    "AnnotationIssue",
    "BBox",
    "EventRecord",
    "EventType",
    "MappingRecord",
    "ObjectRecord",
    "ObjectType",
    "Parsed",
]

OBJECTS_SUFFIX = ".viratdata.objects.txt"
EVENTS_SUFFIX = ".viratdata.events.txt"
MAPPING_SUFFIX = ".viratdata.mapping.txt"
_SUFFIXES = (OBJECTS_SUFFIX, EVENTS_SUFFIX, MAPPING_SUFFIX)

#: Largest absolute value accepted in any field (keeps every value in int32).
MAX_VALUE = 2**31 - 1

BBox = tuple[int, int, int, int]
"""A box ``(left x, top y, width, height)`` in pixels."""


class ObjectType(IntEnum):
    """VIRAT object types (last column of the objects file)."""

    PERSON = 1
    CAR = 2
    VEHICLE = 3
    OBJECT = 4
    BIKE = 5


class EventType(IntEnum):
    """VIRAT Release 2.0 event types (second column of events and mapping files)."""

    LOADING = 1
    UNLOADING = 2
    OPEN_TRUNK = 3
    CLOSE_TRUNK = 4
    GET_INTO_VEHICLE = 5
    GET_OUT_OF_VEHICLE = 6
    GESTURING = 7
    DIGGING = 8
    CARRYING = 9
    RUNNING = 10
    ENTERING_FACILITY = 11
    EXITING_FACILITY = 12


WANDER = "wander"
EVENT_SYMBOLS: Mapping[EventType, str] = MappingProxyType(
    {
        EventType.LOADING: "load",
        EventType.UNLOADING: "unload",
        EventType.OPEN_TRUNK: "open",
        EventType.CLOSE_TRUNK: "close",
        EventType.GET_INTO_VEHICLE: "getin",
        EventType.GET_OUT_OF_VEHICLE: "getout",
    }
)
"""Terminal symbol of each action event type; the other types have none."""
TERMINALS: tuple[str, ...] = (*EVENT_SYMBOLS.values(), WANDER)
"""Every symbol `Clip.step_records` can assign, in a fixed order."""

DELIVERY = "delivery"
COLLECTION = "collection"
OTHER = "other"
ACTIVITIES: tuple[str, ...] = (DELIVERY, COLLECTION, OTHER)


# --------------------------------------------------------------------------- issues, errors


@dataclass(frozen=True)
class AnnotationIssue:
    """Something wrong in an annotation file, located for the log.

    ``line`` is 1-based, or None for a problem that is not on one line (for example a
    disagreement between two files). ``skipped`` tells whether the record was dropped
    (True) or kept as read (False). ``str(issue)`` reads ``path:line: message``.
    """

    path: str
    line: int | None
    message: str
    skipped: bool = True

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path}:{self.line}"
        kept = "" if self.skipped else " (kept)"
        return f"{where}: {self.message}{kept}"


def issue_lines(issues: Sequence[AnnotationIssue], first: int = 5) -> list[str]:
    """``issues`` for a log or a terminal: a count (how many records were skipped), then
    the ``first`` few as ``path:line: message``; [] for none. A file with thousands of bad
    lines gives a few lines, not thousands."""
    if not issues:
        return []
    skipped = sum(1 for i in issues if i.skipped)
    files = len({i.path for i in issues})
    head = (f"{len(issues)} annotation issue{'s' if len(issues) != 1 else ''} in {files} "
            f"file{'s' if files != 1 else ''} ({skipped} record{'s' if skipped != 1 else ''} "
            "skipped)")
    lines = [head + (f"; the first {first}:" if len(issues) > first else ":")]
    lines += [f"  {issue}" for issue in issues[:first]]
    return lines


class AnnotationFileNotFoundError(FileNotFoundError):
    """A VIRAT annotation file that should exist does not; ``filename`` names it."""

    def __init__(self, path: str | Path, kind: str):
        super().__init__(errno.ENOENT, f"VIRAT {kind} annotation file not found", str(path))
        self.kind = kind

    def __str__(self) -> str:
        return f"VIRAT {self.kind} annotation file not found: {self.filename}"


# --------------------------------------------------------------------------- records


def _int(name: str, value: object, lo: int = 0, hi: int = MAX_VALUE) -> int:
    return checked_int(value, name, minimum=lo, maximum=hi)


def _bbox(value: object) -> BBox:
    try:
        x, y, w, h = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"bbox must be (x, y, width, height), got {value!r}") from None
    return (
        _int("bbox x", x, -MAX_VALUE),
        _int("bbox y", y, -MAX_VALUE),
        _int("bbox width", w),
        _int("bbox height", h),
    )


def _enum(cls: type[IntEnum], name: str, value: object) -> IntEnum:
    number = _int(name, value, -MAX_VALUE)
    try:
        return cls(number)
    except ValueError:
        known = ", ".join(f"{m.value} {m.name.lower()}" for m in cls)
        raise ValueError(f"unknown {name} {number} (known: {known})") from None


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class ObjectRecord:
    """One line of an objects file: where object ``object_id`` is in ``frame``.

    Construction checks and normalises the fields (numpy integers become ``int``,
    ``object_type`` becomes `ObjectType`) and raises ValueError on invalid ones.
    ``duration`` is the track length the file declares; it is carried, not checked.
    """

    object_id: int
    duration: int
    frame: int
    bbox: BBox
    object_type: ObjectType

    def __post_init__(self) -> None:
        _set(self, "object_id", _int("object id", self.object_id))
        _set(self, "duration", _int("object duration", self.duration))
        _set(self, "frame", _int("frame", self.frame))
        _set(self, "bbox", _bbox(self.bbox))
        _set(self, "object_type", _enum(ObjectType, "object type", self.object_type))


@dataclass(frozen=True)
class EventRecord:
    """One line of an events file: the box of event ``event_id`` in ``frame``.

    ``start_frame`` and ``end_frame`` are inclusive and ``frame`` lies between them.
    """

    event_id: int
    event_type: EventType
    duration: int
    start_frame: int
    end_frame: int
    frame: int
    bbox: BBox

    def __post_init__(self) -> None:
        _set(self, "event_id", _int("event id", self.event_id))
        _set(self, "event_type", _enum(EventType, "event type", self.event_type))
        _set(self, "duration", _int("event duration", self.duration))
        _set(self, "start_frame", _int("start frame", self.start_frame))
        _set(self, "end_frame", _int("end frame", self.end_frame))
        _set(self, "frame", _int("frame", self.frame))
        _set(self, "bbox", _bbox(self.bbox))
        if self.end_frame < self.start_frame:
            raise ValueError(f"end frame {self.end_frame} before start frame {self.start_frame}")
        if not self.start_frame <= self.frame <= self.end_frame:
            raise ValueError(
                f"frame {self.frame} outside the event [{self.start_frame}, {self.end_frame}]"
            )


@dataclass(frozen=True)
class MappingRecord:
    """One line of a mapping file: event ``event_id`` and the ids of the objects in it.

    ``object_ids`` is normalised to a sorted tuple of distinct ids; the file's object
    count and flags are derived from it (`n_objects`, `flags`).
    """

    event_id: int
    event_type: EventType
    duration: int
    start_frame: int
    end_frame: int
    object_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _set(self, "event_id", _int("event id", self.event_id))
        _set(self, "event_type", _enum(EventType, "event type", self.event_type))
        _set(self, "duration", _int("event duration", self.duration))
        _set(self, "start_frame", _int("start frame", self.start_frame))
        _set(self, "end_frame", _int("end frame", self.end_frame))
        if self.end_frame < self.start_frame:
            raise ValueError(f"end frame {self.end_frame} before start frame {self.start_frame}")
        if isinstance(self.object_ids, str | bytes):
            raise ValueError(f"object_ids must be integers, got {self.object_ids!r}")
        try:
            ids = sorted({_int("object id", i) for i in self.object_ids})
        except TypeError:
            raise ValueError(f"object_ids must be integers, got {self.object_ids!r}") from None
        _set(self, "object_ids", tuple(ids))

    @property
    def n_objects(self) -> int:
        """Number of involved objects (the sixth column)."""
        return len(self.object_ids)

    def flags(self, n_flags: int) -> tuple[int, ...]:
        """The 0/1 flag columns for object ids ``0 .. n_flags - 1``."""
        if self.object_ids and n_flags <= self.object_ids[-1]:
            raise ValueError(
                f"event {self.event_id} involves object {self.object_ids[-1]}, "
                f"which needs more than {n_flags} flags"
            )
        involved = set(self.object_ids)
        return tuple(int(i in involved) for i in range(n_flags))


T = TypeVar("T")


class Parsed(NamedTuple, Generic[T]):
    """What a reader returns: the records kept, in file order, and the issues found."""

    records: list[T]
    issues: list[AnnotationIssue]
