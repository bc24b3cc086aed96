"""People among people (`LiveTrackerConfig.occluded_cover`, ``confirm_at_start``): a
track hidden behind a nearer person is reported at its prediction for a while, one that
vanishes in the open is not; the first frame's people are confirmed at once."""

from __future__ import annotations

import numpy as np
import pytest

from stare.vision.tracking import LiveTracker, LiveTrackerConfig
from stare.vision.tracking.cover import occluded

SETTINGS = dict(person_model=None, min_hits=2, coast_report_frames=0, merge_overlap=1.0,
                birth_max_overlap=0.5, occluded_cover=0.7, occluded_report_frames=3)


def test_a_box_is_occluded_only_by_a_nearer_box_covering_enough_of_it():
    behind = np.array([[100.0, 100.0, 40.0, 100.0]])  # bottom at 200
    nearer = np.array([[95.0, 110.0, 50.0, 110.0]])  # bottom at 220, covers all of it
    farther = np.array([[95.0, 80.0, 50.0, 110.0]])  # bottom at 190
    beside = np.array([[130.0, 110.0, 50.0, 110.0]])  # nearer, covers a quarter
    assert occluded(behind, nearer, 0.7).tolist() == [True]
    assert occluded(behind, farther, 0.7).tolist() == [False]
    assert occluded(behind, beside, 0.7).tolist() == [False]
    assert occluded(behind, beside, 0.2).tolist() == [True]
    assert occluded(behind, np.zeros((0, 4)), 0.7).tolist() == [False]


def _walk(hidden_by_front: bool, frames: int = 10) -> list[list[int]]:
    """Person 1 walks right, far (bottom 200); person 2 stands nearer (bottom 230) where
    1 passes behind them, or away from 1's path. Person 1 is not detected from frame 4."""
    tracker = LiveTracker(LiveTrackerConfig(**SETTINGS))
    front = (130.0, 115.0, 70.0, 115.0) if hidden_by_front else (400.0, 115.0, 70.0, 115.0)
    out = []
    for f in range(frames):
        walker = (120.0 + 4 * f, 100.0, 40.0, 100.0)
        detections = [front] + ([walker] if f < 4 else [])
        out.append(sorted(s.track_id for s in tracker.update(detections, f)))
    return out


def test_a_track_hidden_behind_a_nearer_person_is_reported_for_a_while():
    ids = _walk(hidden_by_front=True)
    # confirmed on frame 1; missed from frame 4, reported for 3 missed frames, then not
    assert ids[1] == [1, 2] and ids[3] == [1, 2]
    assert ids[4:7] == [[1, 2]] * 3
    assert ids[7:] == [[1]] * 3


def test_a_track_lost_in_the_open_is_not_reported():
    ids = _walk(hidden_by_front=False)
    assert ids[3] == [1, 2]
    assert ids[4:] == [[1]] * 6


def test_the_first_frames_people_are_confirmed_at_once_later_ones_are_not():
    tracker = LiveTracker(LiveTrackerConfig(**SETTINGS, confirm_at_start=True))
    first = tracker.update([(10.0, 10.0, 30.0, 80.0), (200.0, 10.0, 30.0, 80.0)], 0)
    assert [s.track_id for s in first] == [1, 2]
    later = [(10.0, 10.0, 30.0, 80.0), (200.0, 10.0, 30.0, 80.0), (400.0, 10.0, 30.0, 80.0)]
    assert [s.track_id for s in tracker.update(later, 1)] == [1, 2]
    assert [s.track_id for s in tracker.update(later, 2)] == [1, 2, 3]


@pytest.mark.parametrize("changes, match", [
    (dict(occluded_cover=1.5), "occluded_cover"),
    (dict(occluded_report_frames=-1), "occluded_report_frames"),
    (dict(confirm_at_start=1), "confirm_at_start"),
])
def test_bad_settings_are_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        LiveTrackerConfig(person_model=None, **changes)


def test_the_foreground_model_can_wait_for_the_detectors_frames():
    from stare.vision.tracking.ssd import SsdConfig

    frame = np.zeros((48, 64, 3), np.uint8)
    seen = {}
    for flag in (False, True):
        config = LiveTrackerConfig.ssd_people(ssd=SsdConfig(every=3),
                                              foreground_with_detector=flag)
        tracker = LiveTracker(config)
        tracker.people.find = lambda *args, **kwargs: np.zeros((0, 4))  # no network needed
        for f in range(7):
            tracker.update(frame, f)
        seen[flag] = tracker.blobs.frames_seen
    assert seen == {False: 7, True: 3}  # frames 0, 3 and 6


def test_a_nearer_person_box_is_no_match_for_the_one_hidden_behind():
    from stare.vision.tracking.assignment import associate

    hidden = [(200.0, 200.0, 35.0, 150.0)]
    nearer = [(170.0, 150.0, 115.0, 290.0)]  # contains the hidden prediction, centre close
    assert associate(hidden, nearer).matches == ((0, 0),)  # the plain gate lets it in
    assert associate(hidden, nearer, max_height_ratio=1.5).matches == ()
    same = [(204.0, 196.0, 36.0, 160.0)]  # the same person, a little taller
    assert associate(hidden, same, max_height_ratio=1.5).matches == ((0, 0),)
    with pytest.raises(ValueError, match="max_height_ratio"):
        associate(hidden, same, max_height_ratio=0.5)
    with pytest.raises(ValueError, match="max_height_ratio"):
        LiveTrackerConfig(max_height_ratio=0.9)


def test_the_foreground_model_at_half_size_keeps_its_blobs():
    """`foreground_scale` 0.5 shrinks the areas and kernels with the frame
    (`config.scaled_blobs`), so a person makes a blob at the same place; below 1 it needs
    a person detector (the person windows read the maps at the preview's size)."""
    from stare.vision.tracking.blobs import BlobConfig, BlobDetector
    from stare.vision.tracking.config import scaled_blobs

    half = scaled_blobs(BlobConfig(min_area_px=200.0, open_px=3, close_px=7), 0.5)
    assert (half.min_area_px, half.open_px, half.close_px) == (50.0, 1, 3)
    with pytest.raises(ValueError, match="foreground_scale"):
        LiveTrackerConfig(foreground_scale=0.5)  # the person windows
    with pytest.raises(ValueError, match="foreground_scale"):
        LiveTrackerConfig.ssd_people(foreground_scale=0.05)
    boxes = {}
    still = np.full((120, 160, 3), 90, np.uint8)
    person = still.copy()
    person[40:100, 60:80] = 220
    for scale in (1.0, 0.5):
        blobs = BlobDetector(scaled_blobs(BlobConfig(bootstrap_frames=2), scale))
        step = round(1 / scale)
        for _ in range(3):
            blobs.detect(still[::step, ::step])
        boxes[scale] = blobs.detect(person[::step, ::step]) / scale
    assert len(boxes[1.0]) == len(boxes[0.5]) == 1
    assert np.abs(boxes[1.0] - boxes[0.5]).max() <= 2
