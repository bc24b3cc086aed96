"""The tracker's use of appearance beyond the handover gate: the look term of the
association cost and the re-identification of a person seen again after a gap."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stare.vision.tracking import LiveTracker, LiveTrackerConfig, associate
from stare.vision.tracking.appearance import appearance, distance, distances
from stare.vision.tracking.blobs import BlobConfig

RED_BLUE = ((200, 40, 40), (40, 40, 200))
GREEN_YELLOW = ((40, 200, 40), (200, 200, 40))


def test_distances_are_opencvs_bhattacharyya_for_every_pair():
    rng = np.random.default_rng(3)
    frames = [cv2.GaussianBlur(rng.integers(0, 256, (60, 40, 3), dtype=np.uint8), (9, 9), 0)
              for _ in range(7)]
    mask = np.full((60, 40), 255, np.uint8)
    looks = [appearance(f, mask, (0, 0, 40, 60)) for f in frames]
    d = distances(looks[:3], looks[3:])
    assert d.shape == (3, 4)
    for a in range(3):
        for b in range(4):
            expected = np.mean([cv2.compareHist(looks[a][k], looks[3 + b][k],
                                                cv2.HISTCMP_BHATTACHARYYA) for k in range(2)])
            assert d[a, b] == pytest.approx(expected, abs=1e-6)
            assert distance(looks[a], looks[3 + b]) == pytest.approx(d[a, b], abs=1e-12)
    assert 0.05 < d.min() and d.max() < 1
    assert distances(looks[:2], looks[:2]).diagonal() == pytest.approx([0, 0], abs=1e-6)


def test_an_extra_cost_decides_between_near_ties_and_never_opens_the_gate():
    tracks = np.array([[0, 0, 10, 20], [12, 0, 10, 20]], float)
    detections = np.array([[6, 0, 10, 20], [7, 0, 10, 20]], float)
    plain = associate(tracks, detections)
    assert plain.matches == ((0, 0), (1, 1))
    swapped = associate(tracks, detections, extra=np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert swapped.matches == ((0, 1), (1, 0))
    far = np.array([[500, 0, 10, 20]], float)
    assert associate(tracks[:1], far, extra=np.array([[-1e9]])).matches == ()


def _gap_frames(after=RED_BLUE, n=110, start=15, hide=(45, 70)):
    """A figure walking right at 1 px per frame; hidden during ``hide`` while it hurries
    on at 3 px per frame, so it comes back ~50 px (0.8 box diagonals) ahead of where a
    constant-velocity prediction puts it, then walks on in the colours ``after``."""
    rng = np.random.default_rng(2)
    background = cv2.GaussianBlur(rng.integers(70, 110, (120, 200, 3), dtype=np.uint8),
                                  (5, 5), 0)
    for f in range(n):
        frame = background.astype(np.float32)
        x = 20 + min(f, hide[0]) - start + 3 * max(0, min(f, hide[1]) - hide[0]) \
            + max(0, f - hide[1])
        top, bottom = RED_BLUE if f < hide[0] else after
        if start <= f and not hide[0] <= f < hide[1]:
            frame[30:60, x:x + 14] = top
            frame[60:90, x:x + 14] = bottom
        frame += rng.normal(0, 2.0, frame.shape)
        yield np.clip(frame, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("reid", "after", "ids"), [
    (2.0, RED_BLUE, 1),  # seen again: the same track
    (0.0, RED_BLUE, 2),  # without re-identification the prediction is too far off
    (2.0, GREEN_YELLOW, 2),  # someone else where the person vanished: a new track
])
def test_a_person_seen_again_after_a_gap_keeps_their_track(reid, after, ids):
    config = LiveTrackerConfig.blob_boxes(
        blobs=BlobConfig(bootstrap_frames=10, min_area_px=50), min_travel=0.0,
        appearance_gate=0.66, reid_distance=reid, look_weight=1.5)
    tracker = LiveTracker(config)
    seen: set[int] = set()
    for f, frame in enumerate(_gap_frames(after)):
        seen.update(s.track_id for s in tracker.update(frame, f))
    assert len(seen) == ids, seen


def test_the_settings_are_checked():
    for bad, message in (({"reid_distance": -1.0}, "reid_distance"),
                         ({"reid_size": 0.9}, "reid_size"),
                         ({"look_weight": float("nan")}, "look_weight")):
        with pytest.raises(ValueError, match=message):
            LiveTrackerConfig(**bad)
    old = LiveTrackerConfig.blob_boxes()
    assert old.reid_distance == 0 and old.look_weight == 0
