"""VIRAT Release 2.0 clips: loading, checking, writing and per-step ground truth.

The annotation file formats and their records are in `stare.virat.records`, the
line parsing and formatting in `stare.virat.text`, the consistency checks in
`stare.virat.checks`, the truth types in `stare.virat.truth` and `Clip` itself in
`stare.virat.clip`; every public name of those modules is re-exported here.

The objects file is required for a clip; the events and mapping files are
optional. A clip without a mapping file has no object-event associations: every
person is ``wander`` throughout and ``other`` as an activity (when the clip has
an events file but no mapping, `load_clip` reports that as an issue). The events
file only adds event boxes; which objects take part and when an event runs come
from the mapping, so a clip with a mapping but no events file has full truth.

Ground truth (`Clip.step_records`): frames are grouped into steps of
``step_frames`` frames, step ``s`` covering the half-open frame range
``[s * step_frames, (s + 1) * step_frames)``. A person is visible in a step when
it has a box in at least one frame of the step; its box for the step is the box
at the last such frame. Its symbol for the step is that of the action event
(types 1-6, see `EVENT_SYMBOLS`) it takes part in which overlaps the step and
started most recently (ties: the higher event id), else ``wander``. Events of
types 7-12 are ignored for symbols. A person's activity is ``delivery`` if it
takes part in an unloading event, else ``collection`` if in a loading event,
else ``other``.

`write_clip` writes the same format, so generated records read back equal.
"""

from __future__ import annotations

import errno
from pathlib import Path

from stare.virat.clip import Clip, ClipFiles, clip_files, write_clip
from stare.virat.records import (
    ACTIVITIES,
    COLLECTION,
    DELIVERY,
    EVENT_SYMBOLS,
    EVENTS_SUFFIX,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    OTHER,
    TERMINALS,
    WANDER,
    AnnotationFileNotFoundError,
    AnnotationIssue,
    BBox,
    EventRecord,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    Parsed,
    issue_lines,
)
from stare.virat.records import MAX_VALUE as MAX_VALUE
from stare.virat.records import T as T
from stare.virat.text import (
    format_events,
    format_mapping,
    format_objects,
    parse_events,
    parse_mapping,
    parse_objects,
    read_events,
    read_mapping,
    read_objects,
)
from stare.virat.truth import EventSpan, StepRecord, Track, TrackTruth

__all__ = [
    "ACTIVITIES",
    "COLLECTION",
    "DELIVERY",
    "EVENTS_SUFFIX",
    "EVENT_SYMBOLS",
    "MAPPING_SUFFIX",
    "OBJECTS_SUFFIX",
    "OTHER",
    "TERMINALS",
    "WANDER",
    "AnnotationFileNotFoundError",
    "AnnotationIssue",
    "issue_lines",
    "BBox",
    "Clip",
    "ClipFiles",
    "EventRecord",
    "EventSpan",
    "EventType",
    "MappingRecord",
    "ObjectRecord",
    "ObjectType",
    "Parsed",
    "StepRecord",
    "Track",
    "TrackTruth",
    "clip_files",
    "format_events",
    "format_mapping",
    "format_objects",
    "list_clips",
    "load_clip",
    "parse_events",
    "parse_mapping",
    "parse_objects",
    "read_events",
    "read_mapping",
    "read_objects",
    "write_clip",
]


def list_clips(directory: str | Path) -> list[Path]:
    """Prefixes of the clips in ``directory`` (those with an objects file), sorted."""
    directory = Path(directory)
    if not directory.is_dir():
        if not directory.exists():
            raise FileNotFoundError(errno.ENOENT, "VIRAT directory not found", str(directory))
        raise NotADirectoryError(errno.ENOTDIR, "not a directory", str(directory))
    return sorted(
        directory / p.name[: -len(OBJECTS_SUFFIX)]
        for p in directory.iterdir()
        if p.name.endswith(OBJECTS_SUFFIX) and len(p.name) > len(OBJECTS_SUFFIX) and p.is_file()
    )


def load_clip(directory_or_prefix: str | Path, *, require_events: bool = False) -> Clip:
    """Read one clip.

    ``directory_or_prefix`` is the common prefix of the clip's files (for example
    ``data/VIRAT_S_000004``), the path of one of them, or a directory holding exactly
    one clip. The objects file must exist; the events and mapping files are optional
    unless ``require_events`` is set. Issues of all files (and disagreements between
    them) are collected in `Clip.issues`.
    """
    location = Path(directory_or_prefix)
    if location.is_dir():
        prefixes = list_clips(location)
        if not prefixes:
            raise AnnotationFileNotFoundError(location / f"*{OBJECTS_SUFFIX}", "objects")
        if len(prefixes) > 1:
            names = ", ".join(p.name for p in prefixes)
            raise ValueError(f"{location} holds {len(prefixes)} clips ({names}); pass a prefix")
        location = prefixes[0]
    expected = clip_files(location)
    objects, issues = read_objects(expected.objects)
    events: list[EventRecord] = []
    mapping: list[MappingRecord] = []
    events_path: Path | None = None
    mapping_path: Path | None = None
    if require_events or expected.events.exists():
        events, more = read_events(expected.events)
        issues += more
        events_path = expected.events
    if require_events or expected.mapping.exists():
        mapping, more = read_mapping(expected.mapping)
        issues += more
        mapping_path = expected.mapping
    elif events:
        issues.append(
            AnnotationIssue(
                str(expected.mapping),
                None,
                f"mapping file missing: {len({e.event_id for e in events})} events are "
                "not attributed to any object",
                skipped=False,
            )
        )
    files = ClipFiles(expected.prefix, expected.objects, events_path, mapping_path)
    return Clip.from_records(
        objects, events, mapping, name=expected.prefix.name, files=files, issues=issues
    )
