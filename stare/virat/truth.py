"""Per-object and per-step ground truth types of a VIRAT clip (`stare.virat.Clip` builds them).

Value types only; `stare.virat.clip.Clip` derives them from the records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stare.virat.records import EVENT_SYMBOLS, BBox, EventType, ObjectType, _int

__all__ = ["EventSpan", "StepRecord", "Track", "TrackTruth"]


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
