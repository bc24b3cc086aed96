"""A VIRAT clip: its files, its records and the ground truth derived from them.

`Clip` and `write_clip` live together because each refers to the other; the rules of
the ground truth are described in `stare.virat`, which re-exports everything here.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from types import MappingProxyType

import numpy as np

from stare.virat.checks import (
    _consistent_events,
    _consistent_mapping,
    _consistent_objects,
    _cross_check,
)
from stare.virat.records import (
    _SUFFIXES,
    COLLECTION,
    DELIVERY,
    EVENTS_SUFFIX,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    OTHER,
    WANDER,
    AnnotationIssue,
    BBox,
    EventRecord,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    _int,
    _set,
)
from stare.virat.text import _check_line_ending, format_events, format_mapping, format_objects
from stare.virat.truth import EventSpan, StepRecord, Track, TrackTruth, _step_frames

__all__ = ["Clip", "ClipFiles", "clip_files", "write_clip"]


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
