"""MOTChallenge reading and writing (stare.evaluation.motchallenge), `stare track-eval` on a
sequence directory, and the HOG detector's box calibration (stare.vision.tracking.hog)."""

from __future__ import annotations

import numpy as np
import pytest

from stare.evaluation.motchallenge import (
    is_sequence,
    load_sequence,
    parse_boxes,
    read_boxes,
    write_boxes,
)
from stare.vision.tracking import TrackState
from stare.vision.tracking.hog import BoxCalibration, HogConfig, fit_calibration

SEQINFO = """[Sequence]
name=SEQ
imDir=img1
frameRate=25
seqLength=3
imWidth=64
imHeight=48
imExt=.jpg
"""


def test_boxes_by_frame_from_zero_and_ignore_marks():
    text = ("1,1,10,20,30,60,1,-1,-1,-1\n"
            "1,2,50.5,20,30,60,1,-1,-1,-1\n"
            "\n"
            "3,1,12,20,30,60,1,-1,-1,-1\n"
            "3,7,0,0,5,5,0,-1,-1,-1\n")  # conf 0 in ground truth: an ignore mark
    got = parse_boxes(text, "gt.txt", ground_truth=True)
    assert got.issues == []
    assert got.boxes_at(0) == [(1, (10.0, 20.0, 30.0, 60.0)), (2, (50.5, 20.0, 30.0, 60.0))]
    assert got.boxes_at(1) == [] and got.boxes_at(2) == [(1, (12.0, 20.0, 30.0, 60.0))]
    assert got.track_ids == [1, 2]
    # as a result file, conf 0 is just a low confidence
    assert parse_boxes(text).track_ids == [1, 2, 7]


def test_bad_lines_are_reported_with_their_number_and_skipped():
    text = ("1,1,10,20,30,60,1,-1,-1,-1\n"
            "1,2,10,20\n"                     # 2: too few fields
            "x,3,10,20,30,60,1,-1,-1,-1\n"    # 3: not a number
            "0,4,10,20,30,60,1,-1,-1,-1\n"    # 4: frames count from 1
            "2,5,10,20,-3,60,1,-1,-1,-1\n"    # 5: negative width
            "1,1,11,20,30,60,1,-1,-1,-1\n"    # 6: id 1 twice in frame 1
            "2,1.5,10,20,30,60,1,-1,-1,-1\n"  # 7: id not an integer
            "2,6,10,20,30,60,1,-1,-1,-1\n")
    got = parse_boxes(text, "seq/gt/gt.txt")
    assert [issue.line for issue in got.issues] == [2, 3, 4, 5, 6, 7]
    messages = [str(issue) for issue in got.issues]
    assert messages[0].startswith("seq/gt/gt.txt:2: 4 fields")
    assert "field 1 is not a number" in messages[1]
    assert "counted from 1" in messages[2] and "positive" in messages[3]
    assert "twice in frame 1" in messages[4] and "field 2 is not an integer" in messages[5]
    assert got.boxes_at(0) == [(1, (10.0, 20.0, 30.0, 60.0))]
    assert got.boxes_at(1) == [(6, (10.0, 20.0, 30.0, 60.0))]


def test_written_tracks_read_back(tmp_path):
    path = tmp_path / "out.txt"
    frames = [(0, [TrackState(3, (1.0, 2.0, 10.0, 20.0), 0.0, 0)]),
              (1, []),
              (2, [(3, (2.25, 2.0, 10.0, 20.0)), (4, (30.0, 5.0, 8.0, 16.0))])]
    assert write_boxes(path, frames) == 3
    lines = path.read_text().splitlines()
    assert lines[0] == "1,3,1.00,2.00,10.00,20.00,1,-1,-1,-1"
    back = read_boxes(path)
    assert back.issues == []
    assert back.boxes_at(2) == [(3, (2.25, 2.0, 10.0, 20.0)), (4, (30.0, 5.0, 8.0, 16.0))]


def test_sequence_directory_with_image_frames(tmp_path):
    import cv2

    seq = tmp_path / "SEQ"
    (seq / "gt").mkdir(parents=True)
    (seq / "img1").mkdir()
    (seq / "seqinfo.ini").write_text(SEQINFO)
    (seq / "gt" / "gt.txt").write_text("1,1,1,1,5,10,1,-1,-1,-1\n2,1,2,1,5,10,1,-1,-1,-1\n")
    for i in range(1, 4):
        cv2.imwrite(str(seq / "img1" / f"{i:06d}.jpg"), np.full((48, 64, 3), 90, np.uint8))
    loaded = load_sequence(seq)
    assert is_sequence(seq) and loaded.name == "SEQ" and loaded.length == 3
    assert (loaded.width, loaded.height, loaded.frame_rate) == (64, 48, 25.0)
    cap = cv2.VideoCapture(loaded.frames)  # the img1/%06d.jpg pattern reads as a video
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 3
    assert loaded.truth.boxes_at(1) == [(1, (2.0, 1.0, 5.0, 10.0))]


def test_sequence_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no seqinfo.ini"):
        load_sequence(tmp_path)
    (tmp_path / "seqinfo.ini").write_text("[Other]\n")
    with pytest.raises(ValueError, match="seqinfo.ini: no \\[Sequence\\] section"):
        load_sequence(tmp_path)
    (tmp_path / "seqinfo.ini").write_text(SEQINFO)
    with pytest.raises(FileNotFoundError, match="no frames: expected SEQ.mp4"):
        load_sequence(tmp_path)
    with pytest.raises(FileNotFoundError, match="box file not found: .*nope.txt"):
        read_boxes(tmp_path / "nope.txt")


def test_track_eval_on_a_sequence_warns_of_bad_lines_and_writes_mot(tmp_path, capsys):
    import cv2

    from stare.cli.main import main

    seq = tmp_path / "SEQ"
    (seq / "gt").mkdir(parents=True)
    (seq / "img1").mkdir()
    (seq / "seqinfo.ini").write_text(SEQINFO)
    (seq / "gt" / "gt.txt").write_text("1,1,1,1,5,10,1,-1,-1,-1\nbad line\n")
    for i in range(1, 4):
        cv2.imwrite(str(seq / "img1" / f"{i:06d}.jpg"), np.full((48, 64, 3), 90, np.uint8))
    out = tmp_path / "tracks.txt"
    assert main(["track-eval", str(seq), "--detector", "blobs", "--write-mot", str(out)]) == 0
    captured = capsys.readouterr()
    assert "gt.txt:2: 2 fields" in captured.err
    assert "SEQ" in captured.out and "MOTA" in captured.out and "MT" in captured.out
    assert out.is_file() and read_boxes(out).issues == []


# --------------------------------------------------------------------- box calibration


def test_calibration_maps_the_window_to_the_person():
    cal = BoxCalibration(dx=0.1, dy=-0.05, width=0.5, height=0.75)
    person = cal.apply([[100.0, 50.0, 64.0, 128.0]])[0]
    # centre (132, 114) moved by (6.4, -6.4); size 32 x 96
    np.testing.assert_allclose(person, [138.4 - 16, 107.6 - 48, 32.0, 96.0])
    with pytest.raises(ValueError, match="width must be > 0"):
        BoxCalibration(width=0.0)


def test_fit_recovers_a_known_calibration_despite_outliers():
    rng = np.random.default_rng(0)
    truth_cal = BoxCalibration(dx=0.02, dy=-0.03, width=0.55, height=0.8)
    dets, gts = [], []
    for _ in range(40):
        d = np.column_stack([rng.uniform(0, 500, 3), rng.uniform(0, 300, 3),
                             np.full(3, 64.0), np.full(3, 128.0)]) * rng.uniform(0.8, 1.6)
        g = truth_cal.apply(d) + rng.normal(0, 0.5, (3, 4))
        g[0, 3] *= 0.6  # a person half hidden: the median ignores it
        dets.append(d)
        gts.append(g)
    fitted, pairs = fit_calibration(dets, gts)
    assert pairs >= 80
    for name in ("dx", "dy", "width", "height"):
        assert getattr(fitted, name) == pytest.approx(getattr(truth_cal, name), abs=0.01)
    with pytest.raises(ValueError, match="nothing to fit"):
        fit_calibration([np.array([[0.0, 0, 10, 20]])], [np.array([[300.0, 300, 10, 20]])])


def test_hog_config_checks():
    with pytest.raises(ValueError, match="min_height_px"):
        HogConfig(min_height_px=100, max_height_px=50)
    with pytest.raises(ValueError, match="every"):
        HogConfig(every=0)
