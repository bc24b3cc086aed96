"""stare.vision.tracking: the Kalman filter, gated Hungarian association, birth/death, and a
moving-rectangle video whose two crossing rectangles keep their ids."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from stare.virat import ObjectRecord, ObjectType, write_clip
from stare.vision.tracking import (
    BoxKalman,
    GroundTruthTracker,
    KalmanNoise,
    LiveTracker,
    LiveTrackerConfig,
    associate,
    cost_matrix,
    iou_matrix,
)
from stare.vision.tracking.assignment import GATED

# --- a synthetic video shared with the MOT and service tests ------------------------------

#: (object id, start x, x velocity, y, BGR colour) at full resolution (640x360).
RECTANGLES = ((1, 40, 5.0, 120, (40, 200, 240)), (2, 560, -5.0, 150, (220, 60, 60)))
RECT_WH = (32, 80)
VIDEO_WH = (640, 360)


def moving_rectangles(n_frames: int = 100, size_wh=VIDEO_WH, seed: int = 0):
    """Yield ``(frame, truth)``: two rectangles crossing horizontally (they overlap around
    frame 52) over a textured, noisy background; ``truth`` = [(id, (x, y, w, h)), ...]."""
    w, h = size_wh
    rng = np.random.default_rng(seed)
    background = cv2.GaussianBlur(rng.integers(60, 120, (h, w, 3), dtype=np.uint8), (5, 5), 0)
    bw, bh = RECT_WH
    for f in range(n_frames):
        frame = background.astype(np.float32)
        truth = []
        for object_id, x0, vx, y, colour in RECTANGLES:
            x = int(round(x0 + vx * f))
            if 0 <= x and x + bw <= w:
                frame[y:y + bh, x:x + bw] = colour
                truth.append((object_id, (x, y, bw, bh)))
        frame += rng.normal(0, 3.0, frame.shape)
        yield np.clip(frame, 0, 255).astype(np.uint8), truth


def write_rectangles_clip(prefix: Path, n_frames: int = 100, fps: float = 30.0) -> Path:
    """Write ``prefix.mp4`` and VIRAT annotation files for `moving_rectangles`."""
    writer = cv2.VideoWriter(str(prefix) + ".mp4", cv2.VideoWriter_fourcc(*"mp4v"), fps,
                             VIDEO_WH)
    assert writer.isOpened()
    records = []
    try:
        for f, (frame, truth) in enumerate(moving_rectangles(n_frames)):
            writer.write(frame)
            records += [ObjectRecord(i, n_frames, f, box, ObjectType.PERSON) for i, box in truth]
    finally:
        writer.release()
    write_clip(prefix, records)
    return Path(str(prefix) + ".mp4")


# --- Kalman filter ------------------------------------------------------------------------

NOISE = KalmanNoise(accel_std_px=1.0, size_accel_std_px=0.5, meas_std_px=2.0,
                    size_meas_std_px=3.0, init_velocity_std_px=10.0)


def test_kalman_initial_state_and_covariance():
    kf = BoxKalman((90, 30, 20, 40), NOISE)
    np.testing.assert_allclose(kf.x, [100, 50, 20, 40, 0, 0, 0, 0])
    np.testing.assert_allclose(np.diag(kf.P), [4, 4, 9, 9, 100, 100, 100, 100])
    assert kf.position_std_px == pytest.approx(2.0)


def test_kalman_predict_and_update_match_the_hand_computation():
    kf = BoxKalman((90, 30, 20, 40), NOISE)
    kf.predict(1)
    # Centre: P_pp = 4 + 100 + 1/4, P_pv = 100 + 1/2, P_vv = 100 + 1.
    assert kf.P[0, 0] == pytest.approx(104.25)
    assert kf.P[0, 4] == pytest.approx(100.5)
    assert kf.P[4, 4] == pytest.approx(101.0)
    # Size: sigma_a = 0.5 -> P_pp = 9 + 100 + 0.25/4, P_pv = 100 + 0.25/2.
    assert kf.P[2, 2] == pytest.approx(109.0625)
    assert kf.P[2, 6] == pytest.approx(100.125)
    kf.update((100, 30, 20, 40))  # centre x measured at 110, the rest as predicted
    s = 104.25 + 4.0
    assert kf.x[0] == pytest.approx(100 + 10 * 104.25 / s)
    assert kf.x[4] == pytest.approx(10 * 100.5 / s)
    np.testing.assert_allclose(kf.x[[1, 2, 3, 5, 6, 7]], [50, 20, 40, 0, 0, 0], atol=1e-12)
    assert kf.P[0, 0] == pytest.approx(104.25 * 4.0 / s)
    assert kf.P[0, 4] == pytest.approx(100.5 * 4.0 / s)
    assert kf.P[4, 4] == pytest.approx(101.0 - 100.5 ** 2 / s)
    assert kf.position_std_px == pytest.approx(math.sqrt(104.25 * 4.0 / s))
    np.testing.assert_allclose(kf.P, kf.P.T, atol=1e-12)


def test_kalman_predict_over_dropped_frames():
    kf = BoxKalman((90, 30, 20, 40), NOISE)
    kf.x[4] = 3.0  # 3 px/frame to the right
    kf.predict(2)
    assert kf.x[0] == pytest.approx(106.0)
    # F P F^T + Q with dt = 2: 4 + 4 * 100 + 16/4.
    assert kf.P[0, 0] == pytest.approx(408.0)
    assert kf.P[0, 4] == pytest.approx(2 * 100 + 8 / 2)
    assert kf.P[4, 4] == pytest.approx(100 + 4)


@pytest.mark.parametrize("bad", [0, -1, float("nan"), True])
def test_kalman_rejects_bad_dt(bad):
    with pytest.raises(ValueError, match="dt must be"):
        BoxKalman((0, 0, 10, 10)).predict(bad)


@pytest.mark.parametrize("box", [(0, 0, 0, 10), (0, 0, 10), (0, float("inf"), 1, 1)])
def test_kalman_rejects_bad_boxes(box):
    with pytest.raises(ValueError, match="a box is"):
        BoxKalman(box)


def test_kalman_noise_checks():
    with pytest.raises(ValueError, match="KalmanNoise.meas_std_px"):
        KalmanNoise(meas_std_px=0)


# --- association --------------------------------------------------------------------------


def test_iou_matrix():
    iou = iou_matrix([(0, 0, 10, 10)], [(5, 0, 10, 10), (0, 0, 10, 10), (20, 20, 5, 5)])
    np.testing.assert_allclose(iou, [[50 / 150, 1.0, 0.0]])


def test_hungarian_maximises_matches_where_greedy_would_not():
    # Detection 0 is the best partner of track 0, but only detection 0 is inside track 1's
    # gate: the optimum gives track 0 detection 1 so both tracks are matched.
    tracks = [(0, 0, 20, 40), (22, 0, 20, 40)]
    detections = [(10, 0, 20, 40), (-12, 0, 20, 40)]
    cost = cost_matrix(tracks, detections)
    assert cost[0, 0] < cost[0, 1] and cost[1, 1] == GATED
    result = associate(tracks, detections)
    assert result.matches == ((0, 1), (1, 0))
    assert result.unmatched_tracks == () and result.unmatched_detections == ()


def test_gating_leaves_far_pairs_unmatched():
    result = associate([(0, 0, 10, 20), (100, 100, 10, 20)], [(2, 1, 10, 20), (400, 0, 10, 20)])
    assert result.matches == ((0, 0),)
    assert result.unmatched_tracks == (1,) and result.unmatched_detections == (1,)
    empty = associate(np.zeros((0, 4)), [(0, 0, 1, 1)])
    assert empty.matches == () and empty.unmatched_detections == (0,)


def test_association_is_optimal_on_random_boxes():
    rng = np.random.default_rng(5)
    for _ in range(50):
        tracks = np.column_stack([rng.uniform(0, 60, (3, 2)), rng.uniform(5, 20, (3, 2))])
        dets = tracks + np.column_stack([rng.normal(0, 6, (3, 2)), rng.normal(0, 2, (3, 2))])
        dets[:, 2:] = np.clip(dets[:, 2:], 1, None)
        cost = cost_matrix(tracks, dets)
        best = min(itertools.permutations(range(3)),
                   key=lambda p: sum(cost[i, p[i]] for i in range(3)))
        expected = tuple((i, best[i]) for i in range(3) if cost[i, best[i]] < GATED)
        assert associate(tracks, dets).matches == expected


def test_association_argument_checks():
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        associate([(0, 0, 1)], [(0, 0, 1, 1)])
    with pytest.raises(ValueError, match="positive widths"):
        associate([(0, 0, 0, 1)], [(0, 0, 1, 1)])
    with pytest.raises(ValueError, match="min_iou"):
        associate([(0, 0, 1, 1)], [(0, 0, 1, 1)], min_iou=2)


# --- birth and death ----------------------------------------------------------------------


def box_at(f: int) -> tuple[float, float, float, float]:
    return (100.0 + 3 * f, 50.0, 20.0, 50.0)


def test_birth_after_min_hits_and_death_after_max_misses():
    config = LiveTrackerConfig(min_hits=3, max_misses=4, min_travel=0.0, coast_report_frames=5)
    tracker = LiveTracker(config)
    assert tracker.update([box_at(0)], 0) == []
    assert tracker.update([box_at(1)], 1) == []
    confirmed = tracker.update([box_at(2)], 2)
    assert [s.track_id for s in confirmed] == [1] and confirmed[0].misses == 0
    for f in range(3, 10):
        assert [s.track_id for s in tracker.update([box_at(f)], f)] == [1]
    for f in range(10, 14):  # four missed frames: still coasting
        states = tracker.update([], f)
        assert [s.misses for s in states] == [f - 9]
        assert tracker.ended_track_ids == ()
    # The coasting box keeps moving at the learnt 3 px/frame.
    assert states[0].bbox_xywh_px[0] == pytest.approx(box_at(13)[0], abs=1.0)
    assert states[0].position_std_px > confirmed[0].position_std_px
    assert tracker.update([], 14) == [] and tracker.ended_track_ids == (1,)
    assert tracker.update([], 15) == [] and tracker.ended_track_ids == ()


def test_noise_never_gets_an_id_and_ids_have_no_gaps():
    tracker = LiveTracker(LiveTrackerConfig(min_hits=3, tentative_max_misses=1, min_travel=0.0))
    rng = np.random.default_rng(1)
    for f in range(30):
        # a real track plus one flicker per frame at a random far-away place
        noise = (rng.uniform(400, 900), rng.uniform(300, 600), 15.0, 30.0)
        states = tracker.update([box_at(f), noise], f)
    assert [s.track_id for s in states] == [1]
    tracker.update([box_at(30), (1000.0, 50.0, 20.0, 50.0)], 30)
    for f in range(31, 34):
        states = tracker.update([box_at(f), (1000.0, 50.0 + f - 30, 20.0, 50.0)], f)
    assert [s.track_id for s in states] == [1, 2]


def test_a_blob_that_never_moves_is_tracked_but_not_reported():
    tracker = LiveTracker(LiveTrackerConfig(min_hits=3, min_travel=0.5, slim_aspect=0.0))
    door = (600.0, 300.0, 30.0, 60.0)
    for f in range(20):  # box_at moves 3 px/frame: half its 50 px height after 9 frames
        states = tracker.update([door, box_at(f)], f)
        if f == 5:
            assert states == []
            hidden = tracker.states(include_hidden=True)
            assert len(hidden) == 2 and all(s.confirmed and s.track_id == -1 for s in hidden)
    assert [(s.track_id, round(s.bbox_xywh_px[0])) for s in states] == [(1, box_at(19)[0])]


def test_fit_box_slides_to_the_foreground():
    from stare.vision.tracking.blobs import fit_box, mask_integral

    mask = np.zeros((100, 200), np.uint8)
    mask[20:60, 50:70] = 255
    integral = mask_integral(mask)
    # 44 -> 49: within 5 % of the full cover (19 of 20 columns), the nearest placement
    assert fit_box(integral, (44, 20, 20, 40)) == (49.0, 20.0, 20.0, 40.0)
    mask[20:60, 70:120] = 255  # an open door next to the person: the box stays put
    assert fit_box(mask_integral(mask), (52, 20, 20, 40)) == (52.0, 20.0, 20.0, 40.0)
    assert fit_box(integral, (150, 20, 20, 40)) is None  # nothing there


def test_protected_boxes_are_not_learnt_into_the_background():
    from stare.vision.tracking import BlobConfig, BlobDetector

    def run(protect):
        blobs = BlobDetector(BlobConfig(bootstrap_frames=1, learning_rate=0.2, min_area_px=1,
                                        min_aspect=0.0, detect_shadows=False))
        frame = np.full((60, 80, 3), 100, np.uint8)
        blobs.detect(frame)
        frame[20:40, 30:40] = 220  # something arrives and stays
        return [len(blobs.detect(frame, protect=protect)) for _ in range(30)]

    faded = run(())
    assert faded[0] == 1 and faded[-1] == 0  # learnt into the background
    assert run([(28, 18, 14, 24)]) == [1] * 30  # stays foreground under its box


def test_dropped_frames_are_predicted_over():
    tracker = LiveTracker(LiveTrackerConfig(min_hits=2, min_travel=0.0))
    for f in (0, 1, 2, 3):
        tracker.update([box_at(f)], f)
    states = tracker.update([box_at(8)], 8)  # frames 4-7 lost: still the same track
    assert [s.track_id for s in states] == [1] and states[0].misses == 0


def test_update_argument_checks():
    tracker = LiveTracker()
    tracker.update([], 5)
    with pytest.raises(ValueError, match="increasing order"):
        tracker.update([], 5)
    with pytest.raises(ValueError, match="non-negative integer"):
        tracker.update([], -1)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        tracker.update([[1, 2, 3]], 6)
    with pytest.raises(ValueError, match="preview scale"):
        tracker.update([], 7, scale=0)
    tracker.update(np.zeros((20, 30, 3), np.uint8), 8)
    with pytest.raises(ValueError, match="differs from the first frame"):
        tracker.update(np.zeros((21, 30, 3), np.uint8), 9)
    with pytest.raises(ValueError, match="min_hits"):
        LiveTrackerConfig(min_hits=0)


# --- the moving-rectangle video -----------------------------------------------------------


def match_ids(states, truth) -> dict[int, int]:
    """truth id -> track id for pairs with IoU >= 0.5."""
    if not states or not truth:
        return {}
    iou = iou_matrix([b for _, b in truth], [s.bbox_xywh_px for s in states])
    out = {}
    for i, (object_id, _) in enumerate(truth):
        j = int(np.argmax(iou[i]))
        if iou[i, j] >= 0.5:
            out[object_id] = states[j].track_id
    return out


def test_ids_stay_stable_through_a_crossing_in_an_mp4(tmp_path):
    video = write_rectangles_clip(tmp_path / "RECT_000", n_frames=100)
    cap = cv2.VideoCapture(str(video))
    # rectangles, not people: the blobs' boxes are the detections
    tracker = LiveTracker(LiveTrackerConfig.blob_boxes(preview_scale=0.5))
    seen: dict[int, set[int]] = {1: set(), 2: set()}
    truths = moving_rectangles(100)
    matched_frames = 0
    try:
        for f in itertools.count():
            ok, frame = cap.read()
            if not ok:
                break
            preview = cv2.resize(frame, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
            states = tracker.update(preview, f)
            _, truth = next(truths)
            for object_id, track_id in match_ids(states, truth).items():
                seen[object_id].add(track_id)
                # 30 bootstrap frames, then half a box height of travel before reporting
                matched_frames += f >= 45
    finally:
        cap.release()
    assert f == 100
    assert len(seen[1]) == 1 and len(seen[2]) == 1 and seen[1] != seen[2], seen
    assert matched_frames >= 2 * 55 * 0.9  # both boxes found in most frames, full-res px
    assert all(s.position_std_px > 0 for s in states)


# --- ground truth -------------------------------------------------------------------------


def test_ground_truth_tracker_holds_boxes_through_gaps_and_ends_tracks(tmp_path):
    records = [ObjectRecord(7, 3, f, (10 + f, 20, 5, 9), ObjectType.PERSON) for f in (2, 3, 6)]
    records += [ObjectRecord(9, 1, 4, (50, 50, 5, 5), ObjectType.PERSON),
                ObjectRecord(3, 1, 4, (0, 0, 40, 20), ObjectType.CAR)]
    write_clip(tmp_path / "GT", records)
    gt = GroundTruthTracker(tmp_path / "GT")
    got = {f: [(s.track_id, s.bbox_xywh_px, s.misses) for s in gt.update(None, f)]
           for f in range(8)}
    assert got[1] == []
    assert got[3] == [(7, (13.0, 20.0, 5.0, 9.0), 0)]
    assert got[4] == [(7, (13.0, 20.0, 5.0, 9.0), 1), (9, (50.0, 50.0, 5.0, 5.0), 0)]
    assert got[5] == [(7, (13.0, 20.0, 5.0, 9.0), 2)]
    assert got[6] == [(7, (16.0, 20.0, 5.0, 9.0), 0)]
    assert got[7] == [] and gt.ended_track_ids == (7,)
    assert gt.boxes_at(5) == [] and gt.boxes_at(4) == [(9, (50, 50, 5, 5))]
    with pytest.raises(ValueError, match="increasing order"):
        gt.update(None, 3)


def test_flat_tracks_are_not_reported_until_they_stand_upright():
    # an open trunk lid sliding along (wider than tall) gets no id; a person does
    tracker = LiveTracker(LiveTrackerConfig(min_hits=2, min_travel=0.0, report_min_aspect=1.3))
    for f in range(6):
        states = tracker.update([(100.0 + 3 * f, 50.0, 60.0, 30.0),
                                 (400.0 + 3 * f, 50.0, 20.0, 50.0)], f)
    assert [s.bbox_xywh_px[2] for s in states] == [pytest.approx(20.0, abs=1.0)]
    assert [s.track_id for s in states] == [1]
    assert len(tracker.states(include_hidden=True)) == 2
