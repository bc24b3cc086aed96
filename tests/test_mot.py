"""stare.evaluation.mot (MOT scores through motmetrics) and ``stare track-eval`` on a small clip."""

from __future__ import annotations

import json

import pytest
from test_tracking import write_rectangles_clip

from stare.cli.main import main
from stare.evaluation.mot import MotAccumulator, summarize
from stare.vision.tracking import TrackState

A = (10.0, 10.0, 20.0, 40.0)
FAR = (300.0, 300.0, 20.0, 40.0)


def test_scores_match_the_hand_count():
    acc = MotAccumulator(0.5)
    acc.update(0, [(1, A)], [(10, A)])
    acc.update(1, [(1, A)], [TrackState(10, A, 1.0, 1)])
    acc.update(2, [(1, A)], [(11, A)])  # identity switch
    acc.update(3, [(1, A)], [(12, FAR)])  # a miss and a false positive
    s = summarize({"clip": acc})
    clip = s["clip"]
    assert (clip.frames, clip.objects, clip.predictions) == (4, 4, 4)
    assert (clip.id_switches, clip.misses, clip.false_positives) == (1, 1, 1)
    assert clip.mota == pytest.approx(1 - 3 / 4)
    assert clip.precision == pytest.approx(3 / 4) and clip.recall == pytest.approx(3 / 4)
    # Best one-to-one id matching: 1 <-> 10 for two frames; IDF1 = 2 * 2 / (4 + 4).
    assert clip.idf1 == pytest.approx(0.5)
    assert clip.motp == pytest.approx(1.0)
    assert s["overall"] == clip


def test_iou_threshold_and_overall_over_clips():
    shifted = (A[0] + 10, A[1], A[2], A[3])  # IoU with A = 1/3
    strict, loose = MotAccumulator(0.5), MotAccumulator(0.3)
    for acc in (strict, loose):
        acc.update(0, [(1, A)], [(1, shifted)])
    s = summarize({"strict": strict, "loose": loose})
    assert s["strict"].misses == 1 and s["strict"].mota == pytest.approx(-1.0)
    assert s["loose"].mota == pytest.approx(1.0)
    assert s["loose"].motp == pytest.approx(1 / 3)
    assert s["overall"].objects == 2 and s["overall"].mota == pytest.approx(0.0)


def test_empty_frames_and_as_dict():
    acc = MotAccumulator()
    acc.update(0, [], [])
    d = summarize({"c": acc}, overall=False)["c"].as_dict()
    assert d["objects"] == 0 and d["mota"] is None or isinstance(d["mota"], float)
    json.dumps(d, allow_nan=False)


def test_argument_checks():
    acc = MotAccumulator()
    acc.update(3, [], [])
    with pytest.raises(ValueError, match="does not follow"):
        acc.update(3, [], [])
    with pytest.raises(ValueError, match="repeat"):
        acc.update(4, [(1, A), (1, A)], [])
    with pytest.raises(ValueError, match="iou_threshold"):
        MotAccumulator(0)
    with pytest.raises(ValueError, match="reserved"):
        summarize({"overall": acc})


def test_track_eval_scores_the_rectangles_clip(tmp_path, capsys):
    write_rectangles_clip(tmp_path / "RECT_000", n_frames=100)
    # rectangles, not people: the blobs' boxes are the detections
    assert main(["track-eval", str(tmp_path), "--preview-scale", "0.5", "--json",
                 "--jpeg-quality", "90", "--person-model", "none"]) == 0
    report = json.loads(capsys.readouterr().out)
    clip = report["clips"]["RECT_000"]
    assert clip["frames"] == 100 and clip["people"] == 2
    assert clip["id_switches"] == 0 and clip["track_ids"] == 2
    # 30 bootstrap frames and the travel before reporting are misses; the rest is right
    assert clip["precision"] > 0.95 and clip["idf1"] > 0.7 and clip["mota"] > 0.5
    assert report["clips"]["overall"]["objects"] == clip["objects"]
    assert main(["track-eval", str(tmp_path / "RECT_000"), "--max-frames", "30"]) == 0
    table = capsys.readouterr().out
    assert "RECT_000" in table and "overall" in table and "IDF1" in table


def test_track_eval_bad_input_exits_2(tmp_path, capsys):
    assert main(["track-eval", str(tmp_path)]) == 2
    assert "holds no VIRAT clip" in capsys.readouterr().err
    write_rectangles_clip(tmp_path / "RECT_000", n_frames=3)
    (tmp_path / "RECT_000.mp4").unlink()
    assert main(["track-eval", str(tmp_path / "RECT_000")]) == 2
    assert "no video for clip" in capsys.readouterr().err
