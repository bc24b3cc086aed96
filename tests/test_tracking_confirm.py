"""Confirmation by n of m detections (`LiveTrackerConfig.confirm_window`) and the
settings for real detections (`LiveTrackerConfig.ssd_people`)."""

from __future__ import annotations

import pytest

from stare.vision.tracking import LiveTracker, LiveTrackerConfig


def box_at(f: int) -> tuple[float, float, float, float]:
    return (100.0 + 3 * f, 200.0, 30.0, 80.0)


def _ids(config: LiveTrackerConfig, pattern: str) -> list[list[int]]:
    """The reported ids per frame for a person detected on the frames marked 'x'."""
    tracker = LiveTracker(config)
    return [[s.track_id for s in tracker.update([box_at(f)] if c == "x" else [], f)]
            for f, c in enumerate(pattern)]


def test_two_of_three_confirms_across_one_miss_two_in_a_row_does_not():
    in_a_row = LiveTrackerConfig(min_hits=2, tentative_max_misses=1, coast_report_frames=0)
    # x . x x: the miss breaks the run, so only the last two hits confirm
    assert _ids(in_a_row, "x.xx") == [[], [], [], [1]]
    two_of_three = LiveTrackerConfig(min_hits=2, confirm_window=3, tentative_max_misses=1,
                                     coast_report_frames=0)
    assert _ids(two_of_three, "x.xx") == [[], [], [1], [1]]
    # x . . x: two misses end the tentative track before its second hit
    assert _ids(two_of_three, "x..x") == [[], [], [], []]


def test_a_window_shorter_than_the_hits_is_refused():
    with pytest.raises(ValueError, match="confirm_window"):
        LiveTrackerConfig(min_hits=3, confirm_window=2)


def test_real_detection_settings_turn_the_blob_rules_off():
    c = LiveTrackerConfig.for_detector("ssd")
    assert c.ssd is not None and c.hog is None and c.person_model is None
    assert c.min_hits == 2 and c.reid_distance == 0 and c.merge_overlap == 0
    with pytest.raises(ValueError, match="at most one"):
        LiveTrackerConfig.ssd_people(hog=LiveTrackerConfig.hog_people().hog)


def test_the_tracker_service_takes_the_detector_as_a_setting():
    from stare.services.tracker import TrackerConfig, make_tracker
    from stare.vision.tracking.ssd import SsdPeople

    tracker = make_tracker(TrackerConfig(detector="ssd", max_misses=7))
    assert isinstance(tracker.people, SsdPeople)
    # the detector's own confirmation, the service's death limit
    assert tracker.config.min_hits == 2 and tracker.config.max_misses == 7
    assert make_tracker(TrackerConfig(person_model="none")).people is None
    # and from a pipeline or the environment, checked against the choices
    import argparse

    from stare.services.runtime.config import config_from_args

    ssd = config_from_args(TrackerConfig, argparse.Namespace(),
                           env={"STARE_DETECTOR": "ssd"})
    assert ssd.detector == "ssd"
    with pytest.raises(ValueError, match="yolo"):
        config_from_args(TrackerConfig, argparse.Namespace(), env={"STARE_DETECTOR": "yolo"})


def _front_person_hits(merge_overlap: float) -> list[int]:
    """Two far people (A, B) and a nearer one (C) whose box holds both of theirs; from
    frame 3 only C is detected (A and B are behind C). C's track's hits after each frame."""
    tracker = LiveTracker(LiveTrackerConfig(person_model=None, min_hits=2,
                                            coast_report_frames=0, birth_max_overlap=0.5,
                                            merge_overlap=merge_overlap))
    a, b, c = (100.0, 200.0, 30.0, 80.0), (140.0, 200.0, 30.0, 80.0), (90.0, 170.0, 100.0, 160.0)
    out = []
    for f in range(6):
        tracker.update([a, b, c] if f < 3 else [c], f)
        front = [s for s in tracker.states(include_hidden=True) if s.bbox_xywh_px[3] > 120]
        out.append(front[0].hits)
    return out


def test_merges_off_the_person_in_front_keeps_their_detection():
    # merge_overlap 0 (the real-footage setting): no merges, C is matched every frame
    assert _front_person_hits(0.0) == [1, 2, 3, 4, 5, 6]
    # with merges, C's box holding the two far tracks' predictions is a "merge" as soon
    # as they are confirmed: all three coast, and the person in front goes unmeasured
    assert _front_person_hits(0.9) == [1, 2, 2, 2, 2, 2]
