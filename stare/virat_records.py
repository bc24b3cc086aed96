"""VIRAT Release 2.0 annotation records: the file formats, parsing, reading and formatting.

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

Reading never fails on content. Every reader returns ``Parsed(records, issues)``:
a malformed line (wrong field count, non-integer or out-of-range value, negative
size, unknown type, duplicate or contradictory line) becomes an
`AnnotationIssue` naming file and line, is skipped, and the rest is read. A few
issues are only notes about a record that was kept (``issue.skipped`` is False),
such as a mapping line whose object count disagrees with its flags (the flags
win). Only a missing file is an error (`AnnotationFileNotFoundError`, a
`FileNotFoundError`).

`format_objects`, `format_events` and `format_mapping` write the same format, so
formatted records parse back equal. Clips (`load_clip`, `Clip`, `write_clip`) are in
`stare.virat`, which re-exports everything public here.
"""

from __future__ import annotations

import errno
import operator
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from types import MappingProxyType
from typing import Generic, NamedTuple, TypeVar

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
    "format_events",
    "format_mapping",
    "format_objects",
    "parse_events",
    "parse_mapping",
    "parse_objects",
    "read_events",
    "read_mapping",
    "read_objects",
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


class AnnotationFileNotFoundError(FileNotFoundError):
    """A VIRAT annotation file that should exist does not; ``filename`` names it."""

    def __init__(self, path: str | Path, kind: str):
        super().__init__(errno.ENOENT, f"VIRAT {kind} annotation file not found", str(path))
        self.kind = kind

    def __str__(self) -> str:
        return f"VIRAT {self.kind} annotation file not found: {self.filename}"


# --------------------------------------------------------------------------- records


def _int(name: str, value: object, lo: int = 0, hi: int = MAX_VALUE) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if not lo <= number <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {number}")
    return number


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


# --------------------------------------------------------------------------- parsing

_FIELD_SEP = re.compile(r"[ \t]+")
_INTEGER = re.compile(r"[+-]?[0-9]+")

_OBJECT_FIELDS = "object id, duration, frame, x, y, width, height, type"
_EVENT_FIELDS = "event id, type, duration, start, end, frame, x, y, width, height"
_MAPPING_FIELDS = "event id, type, duration, start, end, number of objects, flags..."


def _lines(text: str) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line number, fields)`` of the non-blank lines of ``text``."""
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    for number, raw in enumerate(text.split("\n"), start=1):
        line = raw.strip(" \t")
        if line:
            yield number, _FIELD_SEP.split(line)


def _integers(fields: list[str]) -> list[int]:
    values = []
    for position, token in enumerate(fields, start=1):
        if not _INTEGER.fullmatch(token):
            shown = token if len(token) <= 20 else token[:20] + "..."
            raise ValueError(f"field {position} is not an integer: {shown!r}")
        value = int(token)
        if abs(value) > MAX_VALUE:
            raise ValueError(f"field {position} is out of range: {value}")
        values.append(value)
    return values


def _parse_lines(text: str, path: str, n_fields: int | None, names: str, build) -> tuple:
    records: list[tuple[int | None, object]] = []
    issues: list[AnnotationIssue] = []
    for number, fields in _lines(text):
        if n_fields is not None and len(fields) != n_fields:
            issues.append(
                AnnotationIssue(
                    path, number, f"expected {n_fields} fields ({names}), got {len(fields)}"
                )
            )
            continue
        try:
            record = build(_integers(fields), issues, path, number)
        except ValueError as error:
            issues.append(AnnotationIssue(path, number, str(error)))
            continue
        records.append((number, record))
    return records, issues


def _build_object(v: list[int], issues, path, line) -> ObjectRecord:
    return ObjectRecord(v[0], v[1], v[2], (v[3], v[4], v[5], v[6]), v[7])


def _build_event(v: list[int], issues, path, line) -> EventRecord:
    return EventRecord(v[0], v[1], v[2], v[3], v[4], v[5], (v[6], v[7], v[8], v[9]))


def _build_mapping(v: list[int], issues, path, line) -> MappingRecord:
    if len(v) < 6:
        raise ValueError(f"expected at least 6 fields ({_MAPPING_FIELDS}), got {len(v)}")
    flags = v[6:]
    bad = [f for f in flags if f not in (0, 1)]
    if bad:
        raise ValueError(f"object flags must be 0 or 1, got {bad[0]}")
    ids = tuple(i for i, f in enumerate(flags) if f)
    record = MappingRecord(v[0], v[1], v[2], v[3], v[4], ids)
    if v[5] != len(ids):
        issues.append(
            AnnotationIssue(
                path,
                line,
                f"event {v[0]} declares {v[5]} objects but flags {len(ids)}; using the flags",
                skipped=False,
            )
        )
    return record


def _consistent_objects(
    items: Iterable[tuple[int | None, ObjectRecord]], path: str
) -> tuple[list[ObjectRecord], list[AnnotationIssue]]:
    """Drop repeated (object, frame) lines and lines changing an object's type."""
    kept: list[ObjectRecord] = []
    issues: list[AnnotationIssue] = []
    seen: dict[tuple[int, int], int | None] = {}
    types: dict[int, tuple[ObjectType, int | None]] = {}
    for line, record in items:
        key = (record.object_id, record.frame)
        if key in seen:
            issues.append(
                AnnotationIssue(
                    path, line, f"object {key[0]} frame {key[1]} repeats{_at(seen[key])}"
                )
            )
            continue
        first = types.setdefault(record.object_id, (record.object_type, line))
        if first[0] != record.object_type:
            issues.append(
                AnnotationIssue(
                    path,
                    line,
                    f"object {record.object_id} has type {int(record.object_type)} here but "
                    f"type {int(first[0])}{_at(first[1])}",
                )
            )
            continue
        seen[key] = line
        kept.append(record)
    return kept, issues


def _consistent_events(
    items: Iterable[tuple[int | None, EventRecord]], path: str
) -> tuple[list[EventRecord], list[AnnotationIssue]]:
    """Drop repeated (event, frame) lines and lines contradicting an event's first line."""
    kept: list[EventRecord] = []
    issues: list[AnnotationIssue] = []
    seen: dict[tuple[int, int], int | None] = {}
    heads: dict[int, tuple[tuple[int, int, int, int], int | None]] = {}
    for line, record in items:
        key = (record.event_id, record.frame)
        if key in seen:
            issues.append(
                AnnotationIssue(
                    path, line, f"event {key[0]} frame {key[1]} repeats{_at(seen[key])}"
                )
            )
            continue
        head = (record.event_type, record.duration, record.start_frame, record.end_frame)
        first = heads.setdefault(record.event_id, (head, line))
        if first[0] != head:
            issues.append(
                AnnotationIssue(
                    path,
                    line,
                    f"event {record.event_id} (type, duration, start, end) = "
                    f"{tuple(map(int, head))} contradicts {tuple(map(int, first[0]))}"
                    f"{_at(first[1])}",
                )
            )
            continue
        seen[key] = line
        kept.append(record)
    return kept, issues


def _consistent_mapping(
    items: Iterable[tuple[int | None, MappingRecord]], path: str
) -> tuple[list[MappingRecord], list[AnnotationIssue]]:
    """Drop repeated lines for the same event id."""
    kept: list[MappingRecord] = []
    issues: list[AnnotationIssue] = []
    seen: dict[int, int | None] = {}
    for line, record in items:
        if record.event_id in seen:
            issues.append(
                AnnotationIssue(
                    path, line, f"event {record.event_id} repeats{_at(seen[record.event_id])}"
                )
            )
            continue
        seen[record.event_id] = line
        kept.append(record)
    return kept, issues


def _at(line: int | None) -> str:
    return "" if line is None else f" (line {line})"


def parse_objects(text: str, path: str | Path = "<objects>") -> Parsed[ObjectRecord]:
    """Parse the text of an objects file; ``path`` only labels the issues."""
    path = str(path)
    items, issues = _parse_lines(text, path, 8, _OBJECT_FIELDS, _build_object)
    records, more = _consistent_objects(items, path)
    return Parsed(records, _by_line(issues + more))


def parse_events(text: str, path: str | Path = "<events>") -> Parsed[EventRecord]:
    """Parse the text of an events file; ``path`` only labels the issues."""
    path = str(path)
    items, issues = _parse_lines(text, path, 10, _EVENT_FIELDS, _build_event)
    records, more = _consistent_events(items, path)
    return Parsed(records, _by_line(issues + more))


def parse_mapping(text: str, path: str | Path = "<mapping>") -> Parsed[MappingRecord]:
    """Parse the text of a mapping file; ``path`` only labels the issues."""
    path = str(path)
    items, issues = _parse_lines(text, path, None, _MAPPING_FIELDS, _build_mapping)
    records, more = _consistent_mapping(items, path)
    return Parsed(records, _by_line(issues + more))


def _by_line(issues: list[AnnotationIssue]) -> list[AnnotationIssue]:
    return sorted(issues, key=lambda i: -1 if i.line is None else i.line)


def _read_text(path: str | Path, kind: str) -> str:
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise AnnotationFileNotFoundError(path, kind) from None
    return data.decode("utf-8", errors="replace")


def read_objects(path: str | Path) -> Parsed[ObjectRecord]:
    """Read an objects file. Raises `AnnotationFileNotFoundError` if it is missing."""
    return parse_objects(_read_text(path, "objects"), path)


def read_events(path: str | Path) -> Parsed[EventRecord]:
    """Read an events file. Raises `AnnotationFileNotFoundError` if it is missing."""
    return parse_events(_read_text(path, "events"), path)


def read_mapping(path: str | Path) -> Parsed[MappingRecord]:
    """Read a mapping file. Raises `AnnotationFileNotFoundError` if it is missing."""
    return parse_mapping(_read_text(path, "mapping"), path)


# --------------------------------------------------------------------------- writing


def _check_line_ending(line_ending: str) -> str:
    if line_ending not in ("\n", "\r\n"):
        raise ValueError(f"line_ending must be '\\n' or '\\r\\n', got {line_ending!r}")
    return line_ending


def _join(rows: Iterable[Iterable[int]], line_ending: str) -> str:
    end = _check_line_ending(line_ending)
    return "".join(" ".join(str(int(v)) for v in row) + end for row in rows)


def format_objects(records: Iterable[ObjectRecord], *, line_ending: str = "\r\n") -> str:
    """The text of an objects file holding ``records`` in order."""
    return _join(
        ((r.object_id, r.duration, r.frame, *r.bbox, r.object_type) for r in records),
        line_ending,
    )


def format_events(records: Iterable[EventRecord], *, line_ending: str = "\r\n") -> str:
    """The text of an events file holding ``records`` in order."""
    return _join(
        (
            (r.event_id, r.event_type, r.duration, r.start_frame, r.end_frame, r.frame, *r.bbox)
            for r in records
        ),
        line_ending,
    )


def format_mapping(
    records: Iterable[MappingRecord], *, n_flags: int | None = None, line_ending: str = "\r\n"
) -> str:
    """The text of a mapping file. Every line gets ``n_flags`` flag columns (default:
    one more than the largest object id involved)."""
    records = list(records)
    if n_flags is None:
        n_flags = max((r.object_ids[-1] for r in records if r.object_ids), default=-1) + 1
    n_flags = _int("n_flags", n_flags)
    return _join(
        (
            (
                r.event_id,
                r.event_type,
                r.duration,
                r.start_frame,
                r.end_frame,
                r.n_objects,
                *r.flags(n_flags),
            )
            for r in records
        ),
        line_ending,
    )
