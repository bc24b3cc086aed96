"""How the live tracker uses its people's looks (`appearance`) in one frame: the handover
gate, the look term of the association cost and re-identification. Apart from
`tracker.LiveTracker`, which calls it in step 4 of its per-frame work, so the tracker's
file stays about tracks."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from stare.vision.tracking.appearance import appearance, distance, distances
from stare.vision.tracking.assignment import GATED, centre_distance
from stare.vision.tracking.config import LiveTrackerConfig

#: Weight of each new look in a track's running mean appearance.
LOOK_RATE = 0.1


class FrameLooks:
    """The looks of one frame's detections ``boxes`` (full-resolution px), each computed
    once. ``frame``: ``(preview, mask, scale)``, or None when there is no preview frame
    or the appearance gate is off (then nothing has a look). The tracks are the tracker's
    own objects: ``look`` (running mean or None), ``strange`` (frames in a row that looked
    like someone else) and ``confirmed``."""

    def __init__(self, config: LiveTrackerConfig, frame, boxes: np.ndarray) -> None:
        self.config = config
        self.frame = frame
        self.boxes = boxes
        self._cache: dict[int, np.ndarray | None] = {}

    def of_box(self, box: np.ndarray) -> np.ndarray | None:
        if self.frame is None:
            return None
        frame, mask, s = self.frame
        return appearance(frame, mask, np.asarray(box, dtype=float) * s)

    def of_detection(self, j: int) -> np.ndarray | None:
        if j not in self._cache:
            self._cache[j] = self.of_box(self.boxes[j])
        return self._cache[j]

    def remember(self, t, box: np.ndarray, detection: int | None) -> None:
        """Fold the look of ``box`` (detection ``detection``, or None for a fitted box)
        into the track's running mean."""
        look = self.of_box(box) if detection is None else self.of_detection(detection)
        if look is not None:
            t.look = look if t.look is None else (1 - LOOK_RATE) * t.look + LOOK_RATE * look

    def stranger(self, t, detection: int) -> bool:
        """Whether a confirmed track's detection has looked like someone else for
        ``appearance_frames`` frames in a row (a person got into a car and another got
        out of it where they vanished); a single odd look (a door in front) is not."""
        if not t.confirmed or t.look is None:
            return False
        look = self.of_detection(detection)
        if look is None or distance(look, t.look) <= self.config.appearance_gate:
            t.strange = 0
            return False
        t.strange += 1
        return t.strange >= self.config.appearance_frames

    def costs(self, tracks: list, free: list[int]) -> np.ndarray | None:
        """``look_weight`` x the appearance distance of each (track, free detection) pair;
        0 where either has no look; None without a frame."""
        if self.frame is None:
            return None
        out = np.zeros((len(tracks), len(free)))
        rows, cols, d = self._distances(tracks, free)
        if len(rows) and len(cols):
            out[np.ix_(rows, cols)] = self.config.look_weight * d
        return out

    def reidentify(self, tracks: list, free: list[int], predicted: np.ndarray
                   ) -> list[tuple[int, int]]:
        """Step 4's re-identification: ``(position in tracks, detection)`` pairs of the
        confirmed tracks left unmatched (``tracks``, predicted boxes ``predicted`` on the
        same rows) and the detections left free, paired by look (`appearance.distance`
        within ``appearance_gate``) inside a wide gate: centres within ``reid_distance``
        track diagonals, heights within a factor ``reid_size``. A person who reappears
        after being hidden or missed for a while is rarely where the constant-velocity
        prediction has drifted to."""
        c = self.config
        if not tracks or not free or self.frame is None:
            return []
        rows, cols, d = self._distances(tracks, free)
        if not rows or not cols:
            return []
        t_boxes = predicted[rows]
        d_boxes = self.boxes[[free[b] for b in cols]]
        scale = np.hypot(t_boxes[:, 2], t_boxes[:, 3])[:, None]
        near = centre_distance(t_boxes, d_boxes) / scale
        size = np.abs(np.log(d_boxes[None, :, 3] / t_boxes[:, None, 3]))
        allowed = (near <= c.reid_distance) & (size <= math.log(c.reid_size)) \
            & (d <= c.appearance_gate)
        if not allowed.any():
            return []
        # the look decides; the distance only breaks ties between equally good looks
        cost = np.where(allowed, d + 0.1 * near, GATED)
        r, k = linear_sum_assignment(cost)
        return [(rows[a], free[cols[b]]) for a, b in zip(r, k, strict=True)
                if cost[a, b] < GATED]

    def _distances(self, tracks: list, free: list[int]):
        """(positions in ``tracks`` with a look, positions in ``free`` with a look, their
        distance matrix)."""
        looks = [self.of_detection(j) for j in free]
        rows = [a for a, t in enumerate(tracks) if t.look is not None]
        cols = [b for b, look in enumerate(looks) if look is not None]
        if not rows or not cols:
            return rows, cols, np.zeros((len(rows), len(cols)))
        return rows, cols, distances([tracks[a].look for a in rows], [looks[b] for b in cols])
