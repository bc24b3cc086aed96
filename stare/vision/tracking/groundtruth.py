"""Ground-truth tracks from VIRAT annotation files, behind the live tracker's interface.

`GroundTruthTracker.update(frame_or_detections, frame_index)` ignores its first argument
and returns the annotated persons of that frame as `TrackState` (``position_std_px`` 0,
track id = VIRAT object id). As in the annotation source (``stare.services.annotations``), a
person is live from its first to its last annotated frame and its box is held through
unannotated frames in between (``misses`` counts the frames since its last box); a person
whose last frame has passed is reported once in `ended_track_ids`. `boxes_at` gives the
exact annotations of a frame (no holding), the reference for MOT scoring.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stare.virat import Clip, ObjectType, Track, load_clip
from stare.vision.tracking.tracker import TrackState


class GroundTruthTracker:
    """Replays one clip's annotated tracks of ``object_type`` (persons by default).

    ``clip``: a `stare.virat.Clip` or anything `stare.virat.load_clip` reads (a clip
    prefix, one of its files, or a directory with one clip).
    """

    def __init__(self, clip: Clip | str | Path, *,
                 object_type: ObjectType | int = ObjectType.PERSON) -> None:
        self.clip = clip if isinstance(clip, Clip) else load_clip(clip)
        self._tracks: dict[int, Track] = dict(sorted(self.clip.tracks(object_type).items()))
        self._last_frame: int | None = None
        self._live: set[int] = set()
        self.ended_track_ids: tuple[int, ...] = ()

    @property
    def n_frames(self) -> int:
        """Frames covered by the annotations (last annotated frame + 1)."""
        return self.clip.n_frames

    @property
    def track_ids(self) -> list[int]:
        return list(self._tracks)

    @property
    def last_frame_index(self) -> int | None:
        return self._last_frame

    def update(self, frame_or_detections, frame_index: int, **_ignored) -> list[TrackState]:
        """The persons live at ``frame_index``, by id (see the module docstring).

        ``frame_or_detections`` is ignored (pass the frame, or None); ``frame_index`` must
        increase from call to call, as for `LiveTracker.update`.
        """
        if isinstance(frame_index, bool) or not isinstance(frame_index, (int, np.integer)) \
                or frame_index < 0:
            raise ValueError(f"frame_index must be a non-negative integer, got {frame_index!r}")
        frame_index = int(frame_index)
        if self._last_frame is not None and frame_index <= self._last_frame:
            raise ValueError(f"frame_index {frame_index} does not follow the previous one "
                             f"({self._last_frame}): frames must come in increasing order")
        self._last_frame = frame_index
        states = []
        for track_id, track in self._tracks.items():
            if not track.first_frame <= frame_index <= track.last_frame:
                continue
            i = int(np.searchsorted(track.frames, frame_index, side="right")) - 1
            box = tuple(float(v) for v in track.boxes[i])
            states.append(TrackState(
                track_id=track_id, bbox_xywh_px=box, position_std_px=0.0,  # type: ignore[arg-type]
                frame_index=frame_index, hits=i + 1,
                misses=frame_index - int(track.frames[i])))
        live = {s.track_id for s in states}
        self.ended_track_ids = tuple(sorted(self._live - live))
        self._live = live
        return states

    def boxes_at(self, frame_index: int) -> list[tuple[int, tuple[int, int, int, int]]]:
        """``(track id, (x, y, w, h))`` of every track annotated exactly at ``frame_index``."""
        out = []
        for track_id, track in self._tracks.items():
            box = track.box_at(frame_index)
            if box is not None:
                out.append((track_id, box))
        return out
