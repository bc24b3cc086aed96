"""Consistency checks of VIRAT records: within one file and between a clip's three files.

Shared by the file parsers (`stare.virat.text`) and `stare.virat.Clip.from_records`,
so records built in memory are checked exactly like records read from a file.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from stare.virat.records import (
    AnnotationIssue,
    EventRecord,
    MappingRecord,
    ObjectRecord,
    ObjectType,
)

__all__: list[str] = []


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


def _cross_check(
    objects: list[ObjectRecord],
    events: list[EventRecord],
    mapping: list[MappingRecord],
    where: Mapping[str, str],
) -> list[AnnotationIssue]:
    """Notes (records kept) where the three files disagree."""
    issues: list[AnnotationIssue] = []
    object_ids = {r.object_id for r in objects}
    for m in mapping:
        unknown = [i for i in m.object_ids if i not in object_ids]
        if unknown:
            issues.append(
                AnnotationIssue(
                    where["mapping"],
                    None,
                    f"event {m.event_id} involves object ids {unknown} that have no boxes",
                    skipped=False,
                )
            )
    if events and mapping:
        heads = {e.event_id: e for e in events}
        mapped = {m.event_id: m for m in mapping}
        for event_id in sorted(heads.keys() - mapped.keys()):
            issues.append(
                AnnotationIssue(
                    where["events"],
                    None,
                    f"event {event_id} has no mapping line: no objects are attributed to it",
                    skipped=False,
                )
            )
        for event_id in sorted(mapped.keys() - heads.keys()):
            issues.append(
                AnnotationIssue(
                    where["mapping"],
                    None,
                    f"event {event_id} has no boxes in the events file",
                    skipped=False,
                )
            )
        for event_id in sorted(mapped.keys() & heads.keys()):
            e, m = heads[event_id], mapped[event_id]
            a = (int(e.event_type), e.start_frame, e.end_frame)
            b = (int(m.event_type), m.start_frame, m.end_frame)
            if a != b:
                issues.append(
                    AnnotationIssue(
                        where["mapping"],
                        None,
                        f"event {event_id} (type, start, end) is {b} here but {a} in the "
                        "events file; using the mapping",
                        skipped=False,
                    )
                )
    return issues
