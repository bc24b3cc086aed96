"""One live track's state and its life: birth, merges, confirmation, reporting, death.

`_Track` is one person's filter and counters; `TrackLifecycle` is the part of
`tracker.LiveTracker` that starts, confirms, numbers and ends tracks (steps 3 and 6-8 of
the `tracker` module docstring). It works on the tracker's ``config``, ``_tracks``,
``_next_id``, ``_steps``, ``frame_size_wh`` and ``ended_track_ids``.
"""

from __future__ import annotations

import math

import numpy as np

from stare.vision.tracking.config import TrackState
from stare.vision.tracking.cover import inside_fraction
from stare.vision.tracking.kalman import BoxKalman, KalmanNoise


class _Track:
    __slots__ = ("kf", "track_id", "confirmed", "hits", "misses", "origin",
                 "travelled", "size", "look", "strange", "recent", "occluded")

    def __init__(self, box, noise: KalmanNoise) -> None:
        self.kf = BoxKalman(box, noise)
        self.track_id: int | None = None  # given when first reported
        self.confirmed = False
        self.hits = 1
        self.misses = 0
        self.origin = (float(self.kf.x[0]), float(self.kf.x[1]))
        self.travelled = 0.0  # farthest distance from the origin, in box heights
        self.size = np.asarray(box, dtype=float)[2:].copy()  # of the last blob measured
        self.look: np.ndarray | None = None  # running mean of `appearance.appearance`
        self.strange = 0  # frames in a row its detection looked like someone else
        self.recent = [True]  # hit or miss on each detection frame, newest last
        self.occluded = False  # missed behind a person nearer the camera (`cover.occluded`)

    def state(self, frame_index: int) -> TrackState:
        return TrackState(
            track_id=-1 if self.track_id is None else self.track_id,
            bbox_xywh_px=self.kf.box_xywh, position_std_px=self.kf.position_std_px,
            frame_index=frame_index, velocity_px_per_frame=self.kf.velocity,
            hits=self.hits, misses=self.misses, confirmed=self.confirmed)

    def still(self, speed_px: float) -> bool:
        return math.hypot(*self.kf.velocity) < speed_px


class TrackLifecycle:
    """Birth, merges, confirmation, reporting and death of `LiveTracker`'s tracks."""

    def _promote(self, t: _Track) -> None:
        """Confirmation and reporting (`tracker` module docstring, steps 6 and 7)."""
        c = self.config
        window = c.confirm_window or c.min_hits
        del t.recent[:-window]
        if not t.confirmed and sum(t.recent) >= c.min_hits:
            t.confirmed = True
        x = t.kf.x
        t.travelled = max(t.travelled, math.hypot(x[0] - t.origin[0], x[1] - t.origin[1])
                          / max(1.0, float(x[3])))
        slim = c.slim_aspect > 0 and t.hits >= c.slim_hits \
            and float(x[3]) >= c.slim_aspect * float(x[2])
        if t.confirmed and t.track_id is None and t.misses == 0 \
                and (t.travelled >= c.min_travel or slim) and self._upright(t):
            t.track_id = self._next_id
            self._next_id += 1

    def _upright(self, t: _Track) -> bool:
        return float(t.kf.x[3]) >= self.config.report_min_aspect * float(t.kf.x[2])

    def _merges(self, predicted: np.ndarray, confirmed: list[int],
                boxes: np.ndarray) -> tuple[set[int], set[int]]:
        """(track indices, detection indices) in merges (`tracker` module docstring, step 3)."""
        if len(confirmed) < 2 or not len(boxes) or self.config.merge_overlap <= 0:
            return set(), set()
        cover = inside_fraction(predicted[confirmed], boxes)  # of each track's box
        tracks: set[int] = set()
        dets: set[int] = set()
        for j in range(len(boxes)):
            inside = [confirmed[k]
                      for k in np.flatnonzero(cover[:, j] >= self.config.merge_overlap)]
            if len(inside) >= 2:
                tracks.update(inside)
                dets.add(j)
        return tracks, dets

    def _births(self, boxes: np.ndarray, skip: set[int] = frozenset()) -> None:
        if not len(boxes):
            return
        others = [t for i, t in enumerate(self._tracks) if i not in skip]
        if others:
            current = np.array([t.kf.box_xywh for t in others])
            inside = inside_fraction(boxes, current).max(axis=1)  # of each detection
        else:
            inside = np.zeros(len(boxes))
        for box, frac in zip(boxes, inside, strict=True):
            if frac <= self.config.birth_max_overlap:
                t = _Track(box, self.config.noise)
                # nobody entered: whoever the first frame shows was there already
                t.confirmed = self.config.confirm_at_start and self._steps == 1
                self._promote(t)
                self._tracks.append(t)

    def _deaths(self) -> None:
        c = self.config
        ended: list[int] = []
        alive: list[_Track] = []
        for t in self._tracks:
            if not t.confirmed:
                limit = c.tentative_max_misses
            elif t.still(c.still_speed_px):
                limit = max(c.max_misses, c.max_misses_still)
            else:
                limit = c.max_misses
            if t.misses <= limit and not self._outside(t):
                alive.append(t)
            elif t.track_id is not None:
                ended.append(t.track_id)
        self._tracks = alive
        self.ended_track_ids = tuple(sorted(ended))

    def _outside(self, t: _Track) -> bool:
        if self.frame_size_wh is None:
            return False
        cx, cy = t.kf.x[0], t.kf.x[1]
        w, h = self.frame_size_wh
        return not (0 <= cx < w and 0 <= cy < h)
