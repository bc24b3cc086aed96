"""VIRAT Release 2.0 clips: loading, checking, writing and per-step ground truth.

The annotation file formats, their records and the line parsing live in
`stare.virat_records`; every public name there is re-exported here.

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
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .virat_records import (
    _SUFFIXES,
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
    _check_line_ending,
    _consistent_events,
    _consistent_mapping,
    _consistent_objects,
    _int,
    _set,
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
from .virat_records import MAX_VALUE as MAX_VALUE
from .virat_records import T as T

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

# --------------------------------------------------------------------------- clip files


@dataclass(frozen=True)
class ClipFiles:
    """The annotation files of one clip; ``events``/``mapping`` are None when absent."""

    prefix: Path
    objects: Path
    events: Path | None
    mapping: Path | None


def _strip_suffix(path: Path) -> Path:
    for suffix in _SUFFIXES:
        if path.name.endswith(suffix):
            return path.with_name(path.name[: -len(suffix)])
    return path


def clip_files(prefix: str | Path) -> ClipFiles:
    """The three file paths of the clip with this prefix (whether they exist or not).

    ``prefix`` may also be the path of one of the three files.
    """
    prefix = _strip_suffix(Path(prefix))
    return ClipFiles(
        prefix,
        prefix.with_name(prefix.name + OBJECTS_SUFFIX),
        prefix.with_name(prefix.name + EVENTS_SUFFIX),
        prefix.with_name(prefix.name + MAPPING_SUFFIX),
    )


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


# --------------------------------------------------------------------------- clip model


@dataclass(frozen=True, eq=False)
class Track:
    """The boxes of one object over time.

    ``frames`` is a read-only int64 array of distinct frames in ascending order and
    ``boxes`` the matching ``(n, 4)`` int64 array of ``(x, y, width, height)`` pixels.
    """

    track_id: int
    object_type: ObjectType
    frames: np.ndarray
    boxes: np.ndarray

    @property
    def first_frame(self) -> int:
        return int(self.frames[0])

    @property
    def last_frame(self) -> int:
        return int(self.frames[-1])

    def __len__(self) -> int:
        return len(self.frames)

    def box_at(self, frame: int) -> BBox | None:
        """The box in ``frame``, or None when the object is not annotated there."""
        i = int(np.searchsorted(self.frames, frame))
        if i < len(self.frames) and self.frames[i] == frame:
            return _as_bbox(self.boxes[i])
        return None

    def last_in(self, frame_start: int, frame_end: int) -> tuple[int, BBox] | None:
        """``(frame, box)`` at the last annotated frame in ``[frame_start, frame_end)``."""
        i = int(np.searchsorted(self.frames, frame_end)) - 1
        if i >= 0 and self.frames[i] >= frame_start:
            return int(self.frames[i]), _as_bbox(self.boxes[i])
        return None

    def steps_present(self, step_frames: int = 15) -> frozenset[int]:
        """The steps in which the object has at least one box."""
        return frozenset(int(s) for s in np.unique(self.frames // _step_frames(step_frames)))


def _as_bbox(row: np.ndarray) -> BBox:
    x, y, w, h = (int(v) for v in row)
    return (x, y, w, h)


def _step_frames(step_frames: int) -> int:
    return _int("step_frames", step_frames, 1)


@dataclass(frozen=True)
class EventSpan:
    """One event of a clip: its type, inclusive frame interval and involved objects.

    ``symbol`` is the terminal of an action event (types 1-6) and None for the others.
    """

    event_id: int
    event_type: EventType
    start_frame: int
    end_frame: int
    object_ids: tuple[int, ...]

    @property
    def symbol(self) -> str | None:
        return EVENT_SYMBOLS.get(self.event_type)

    def overlaps(self, frame_start: int, frame_end: int) -> bool:
        """True when the event runs in some frame of ``[frame_start, frame_end)``."""
        return self.start_frame < frame_end and self.end_frame >= frame_start


@dataclass(frozen=True, order=True)
class TrackTruth:
    """The truth for one visible person in one step.

    ``bbox_xywh_px`` is the box at ``frame``, the last frame of the step where the
    person is annotated; ``event_id`` is the event that gave ``symbol`` (None for
    ``wander``); ``activity`` is the person's activity label for the whole clip.
    """

    track_id: int
    bbox_xywh_px: BBox
    symbol: str
    activity: str
    frame: int
    event_id: int | None = None


@dataclass(frozen=True)
class StepRecord:
    """One step: frames ``[frame_start, frame_end)`` and the persons visible in it,
    ordered by track id."""

    step: int
    frame_start: int
    frame_end: int
    tracks: tuple[TrackTruth, ...] = ()

    def by_track(self) -> dict[int, TrackTruth]:
        return {t.track_id: t for t in self.tracks}


@dataclass(frozen=True)
class Clip:
    """The annotations of one VIRAT clip and the ground truth derived from them.

    Build it with `load_clip` or `Clip.from_records` (which also checks the records).
    ``issues`` holds everything reported while reading and checking.
    """

    name: str
    objects: tuple[ObjectRecord, ...]
    events: tuple[EventRecord, ...] = ()
    mapping: tuple[MappingRecord, ...] = ()
    issues: tuple[AnnotationIssue, ...] = ()
    files: ClipFiles | None = None

    def __post_init__(self) -> None:
        for name in ("objects", "events", "mapping", "issues"):
            _set(self, name, tuple(getattr(self, name)))

    @classmethod
    def from_records(
        cls,
        objects: Iterable[ObjectRecord],
        events: Iterable[EventRecord] = (),
        mapping: Iterable[MappingRecord] = (),
        *,
        name: str = "",
        files: ClipFiles | None = None,
        issues: Iterable[AnnotationIssue] = (),
    ) -> Clip:
        """A clip from records, after dropping duplicates and contradictions and
        checking the files against each other (all reported in ``issues``)."""
        where = {
            "objects": str(files.objects) if files else "<objects>",
            "events": str(files.events) if files and files.events else "<events>",
            "mapping": str(files.mapping) if files and files.mapping else "<mapping>",
        }
        found = list(issues)
        kept_objects, more = _consistent_objects(((None, r) for r in objects), where["objects"])
        found += more
        kept_events, more = _consistent_events(((None, r) for r in events), where["events"])
        found += more
        kept_mapping, more = _consistent_mapping(((None, r) for r in mapping), where["mapping"])
        found += more
        found += _cross_check(kept_objects, kept_events, kept_mapping, where)
        return cls(
            name, tuple(kept_objects), tuple(kept_events), tuple(kept_mapping), tuple(found), files
        )

    # ---- frames and tracks

    @cached_property
    def n_frames(self) -> int:
        """One past the last frame mentioned by any annotation (0 for an empty clip)."""
        last = [r.frame for r in self.objects]
        last += [r.end_frame for r in self.events]
        last += [r.end_frame for r in self.mapping]
        return max(last, default=-1) + 1

    @cached_property
    def _tracks(self) -> Mapping[int, Track]:
        rows: dict[int, list[ObjectRecord]] = {}
        for record in self.objects:
            rows.setdefault(record.object_id, []).append(record)
        tracks = {}
        for object_id in sorted(rows):
            records = rows[object_id]
            kind = records[0].object_type
            by_frame: dict[int, BBox] = {}
            for r in records:
                if r.object_type == kind:
                    by_frame.setdefault(r.frame, r.bbox)
            frames = np.array(sorted(by_frame), dtype=np.int64)
            boxes = np.array([by_frame[f] for f in frames.tolist()], dtype=np.int64)
            frames.setflags(write=False)
            boxes.setflags(write=False)
            tracks[object_id] = Track(object_id, kind, frames, boxes.reshape(-1, 4))
        return MappingProxyType(tracks)

    def tracks(self, object_type: ObjectType | int | None = None) -> dict[int, Track]:
        """Tracks by object id (ascending), all of them or those of one type."""
        return {
            i: t
            for i, t in self._tracks.items()
            if object_type is None or t.object_type == object_type
        }

    def person_tracks(self) -> dict[int, Track]:
        """The tracks of the persons (object type 1), by object id."""
        return self.tracks(ObjectType.PERSON)

    def steps_present(self, step_frames: int = 15) -> dict[int, frozenset[int]]:
        """For each person, the steps in which it is visible."""
        return {i: t.steps_present(step_frames) for i, t in self.person_tracks().items()}

    # ---- events and truth

    @cached_property
    def _spans(self) -> tuple[EventSpan, ...]:
        spans = {
            m.event_id: EventSpan(
                m.event_id, m.event_type, m.start_frame, m.end_frame, m.object_ids
            )
            for m in self.mapping
        }
        for e in self.events:
            if e.event_id not in spans:
                spans[e.event_id] = EventSpan(
                    e.event_id, e.event_type, e.start_frame, e.end_frame, ()
                )
        return tuple(spans[i] for i in sorted(spans))

    def event_spans(self) -> tuple[EventSpan, ...]:
        """Every event, by id. Interval and objects come from the mapping; an event
        only in the events file has no objects."""
        return self._spans

    @cached_property
    def _involvement(self) -> Mapping[int, tuple[EventSpan, ...]]:
        found: dict[int, list[EventSpan]] = {}
        for span in self._spans:
            for object_id in span.object_ids:
                found.setdefault(object_id, []).append(span)
        return MappingProxyType({i: tuple(s) for i, s in found.items()})

    def events_of(self, object_id: int) -> tuple[EventSpan, ...]:
        """The events object ``object_id`` takes part in, by event id."""
        return self._involvement.get(object_id, ())

    def involved_persons(self) -> dict[int, tuple[int, ...]]:
        """For each event, the ids of the persons taking part (ascending)."""
        persons = self.person_tracks()
        return {s.event_id: tuple(i for i in s.object_ids if i in persons) for s in self._spans}

    def activity_of(self, object_id: int) -> str:
        """``delivery`` if the object takes part in an unloading, else ``collection`` if
        in a loading, else ``other``."""
        types = {s.event_type for s in self.events_of(object_id)}
        if EventType.UNLOADING in types:
            return DELIVERY
        if EventType.LOADING in types:
            return COLLECTION
        return OTHER

    def activity_labels(self) -> dict[int, str]:
        """The activity label of each person, by object id."""
        return {i: self.activity_of(i) for i in self.person_tracks()}

    def symbol_in(self, object_id: int, frame_start: int, frame_end: int) -> tuple[str, int | None]:
        """``(symbol, event id)`` of the object over frames ``[frame_start, frame_end)``:
        the action event it takes part in that overlaps the range and started most
        recently (ties: higher event id), else ``(WANDER, None)``."""
        best: EventSpan | None = None
        for span in self.events_of(object_id):
            if span.symbol is None or not span.overlaps(frame_start, frame_end):
                continue
            if best is None or (span.start_frame, span.event_id) > (
                best.start_frame,
                best.event_id,
            ):
                best = span
        if best is None:
            return WANDER, None
        return best.symbol, best.event_id  # type: ignore[return-value]

    def symbols(self, track_id: int, step_frames: int = 15) -> dict[int, str]:
        """The true symbol of one person in each step where it is visible."""
        sf = _step_frames(step_frames)
        track = self._tracks[track_id]
        return {
            s: self.symbol_in(track_id, s * sf, (s + 1) * sf)[0]
            for s in sorted(track.steps_present(sf))
        }

    def step_records(
        self, step_frames: int = 15, *, n_frames: int | None = None
    ) -> Iterator[StepRecord]:
        """Yield the truth of every step ``0, 1, ...`` up to the one holding frame
        ``n_frames - 1`` (default `n_frames`), including steps with nobody visible."""
        sf = _step_frames(step_frames)
        total = self.n_frames if n_frames is None else _int("n_frames", n_frames)
        persons = list(self.person_tracks().values())
        activities = {t.track_id: self.activity_of(t.track_id) for t in persons}
        for step in range(-(-total // sf)):
            start, end = step * sf, (step + 1) * sf
            truths = []
            for track in persons:
                if track.first_frame >= end or track.last_frame < start:
                    continue
                hit = track.last_in(start, end)
                if hit is None:
                    continue
                frame, box = hit
                symbol, event_id = self.symbol_in(track.track_id, start, end)
                truths.append(
                    TrackTruth(
                        track.track_id, box, symbol, activities[track.track_id], frame, event_id
                    )
                )
            yield StepRecord(step, start, end, tuple(truths))

    def steps(
        self, step_frames: int = 15, *, n_frames: int | None = None
    ) -> tuple[StepRecord, ...]:
        """All of `step_records` as a tuple."""
        return tuple(self.step_records(step_frames, n_frames=n_frames))

    def write(self, prefix: str | Path, *, line_ending: str = "\r\n") -> ClipFiles:
        """Write this clip's records with `write_clip`."""
        return write_clip(prefix, self.objects, self.events, self.mapping, line_ending=line_ending)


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


def write_clip(
    prefix: str | Path,
    objects: Iterable[ObjectRecord] | Clip,
    events: Iterable[EventRecord] = (),
    mapping: Iterable[MappingRecord] = (),
    *,
    line_ending: str = "\r\n",
) -> ClipFiles:
    """Write the three files of a clip at ``prefix`` (the directory must exist).

    ``objects`` may be a `Clip`, whose records are then written (``events`` and
    ``mapping`` must be left empty). All three files are written, empty ones
    included. Mapping lines carry one flag per object id from 0 to the largest id in
    the objects or the mapping, as in the VIRAT release. Lines end in CRLF like the
    release unless ``line_ending="\\n"``. Reading the files back gives equal records.
    """
    if isinstance(objects, Clip):
        if events or mapping:
            raise ValueError("pass either a Clip or records, not both")
        objects, events, mapping = objects.objects, objects.events, objects.mapping
    objects, events, mapping = list(objects), list(events), list(mapping)
    _check_line_ending(line_ending)
    largest = max((r.object_id for r in objects), default=-1)
    largest = max([largest, *(r.object_ids[-1] for r in mapping if r.object_ids)])
    files = clip_files(prefix)
    texts = (
        (files.objects, format_objects(objects, line_ending=line_ending)),
        (files.events, format_events(events, line_ending=line_ending)),
        (files.mapping, format_mapping(mapping, n_flags=largest + 1, line_ending=line_ending)),
    )
    for path, text in texts:
        path.write_bytes(text.encode("ascii"))
    return files
