"""The text of VIRAT annotation files: parsing, reading and formatting records.

Reading never fails on content. Every reader returns ``Parsed(records, issues)``:
a malformed line (wrong field count, non-integer or out-of-range value, negative
size, unknown type, duplicate or contradictory line) becomes an
`AnnotationIssue` naming file and line, is skipped, and the rest is read. A few
issues are only notes about a record that was kept (``issue.skipped`` is False),
such as a mapping line whose object count disagrees with its flags (the flags
win). Only a missing file is an error (`AnnotationFileNotFoundError`, a
`FileNotFoundError`).

`format_objects`, `format_events` and `format_mapping` write the same format, so
formatted records parse back equal. The file formats are described in
`stare.virat.records`; everything public here is re-exported by `stare.virat`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from pathlib import Path

from stare.virat.checks import _consistent_events, _consistent_mapping, _consistent_objects
from stare.virat.records import (
    MAX_VALUE,
    AnnotationFileNotFoundError,
    AnnotationIssue,
    EventRecord,
    MappingRecord,
    ObjectRecord,
    Parsed,
    _int,
)

__all__ = [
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
