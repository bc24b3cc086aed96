"""The live tracker's pieces for merged and strided input: slim reporting, still
foreground left out of the mask fit, background learning per video frame."""

from __future__ import annotations

import numpy as np
import pytest

from stare.vision.tracking import BlobConfig, BlobDetector, LiveTracker, LiveTrackerConfig
from stare.vision.tracking.blobs import fit_box, mask_integral


def test_a_slim_standing_person_is_reported_without_travelling():
    person = (300.0, 100.0, 20.0, 60.0)  # height 3 x width: a standing person
    door = (600.0, 300.0, 30.0, 60.0)  # 2 x: not slim enough
    for slim, expected in ((2.2, [1]), (0.0, [])):
        tracker = LiveTracker(LiveTrackerConfig(min_hits=3, min_travel=0.5, slim_aspect=slim,
                                                slim_hits=8))
        reported = [[s.track_id for s in tracker.update([person, door], f)] for f in range(12)]
        assert reported[6] == [] and reported[-1] == expected  # after 8 hits, not before


def test_still_foreground_is_marked_and_not_fitted():
    blobs = BlobDetector(BlobConfig(bootstrap_frames=1, learning_rate=0.0, min_area_px=1,
                                    detect_shadows=False, still_frames=5))
    frame = np.full((60, 80, 3), 100, np.uint8)
    blobs.detect(frame)
    for f in range(8):
        frame[10:40, 10:20] = 220  # a door: opens and stays
        frame[10:40, 50:60] = 200 if f % 2 else 240  # a person: keeps changing
        blobs.detect(frame)
        if f == 2:
            assert not blobs.still.any()
    assert blobs.still[12:38, 12:18].all() and not blobs.still[10:40, 50:60].any()
    integral = mask_integral(blobs.mask, blobs.still, 0.0)
    assert fit_box(integral, (12, 10, 10, 30), search=0.3) is None  # only the door there
    assert fit_box(mask_integral(blobs.mask), (12, 10, 10, 30)) is not None


def test_background_learning_keeps_its_pace_per_frame_whatever_the_stride():
    def calls_to_fade(stride):
        blobs = BlobDetector(BlobConfig(bootstrap_frames=1, learning_rate=0.02, min_area_px=1,
                                        detect_shadows=False))
        frame = np.full((60, 80, 3), 100, np.uint8)
        blobs.detect(frame)
        frame[20:40, 30:40] = 220  # something arrives and stays
        for n in range(1, 400):
            if not len(blobs.detect(frame, frames=stride)):
                return n
        raise AssertionError("never learnt into the background")

    one, three = calls_to_fade(1), calls_to_fade(3)
    assert 10 < one and abs(3 * three - one) <= 3  # the same number of video frames
    with pytest.raises(ValueError, match="frames must be a positive integer"):
        BlobDetector().detect(np.zeros((8, 8, 3), np.uint8), frames=0)


def test_track_eval_scores_only_the_frames_the_ingest_previews(tmp_path):
    from test_tracking import write_rectangles_clip

    from stare.cli.track import track_clip

    write_rectangles_clip(tmp_path / "rect", n_frames=60)
    every = track_clip(tmp_path / "rect", preview_scale=0.5)
    half = track_clip(tmp_path / "rect", preview_scale=0.5, preview_every=2, step_frames=15)
    assert every["accumulator"].frames == 60
    assert half["accumulator"].frames == 32 and half["frames"] == 60  # 8 of each 15
