"""Person windows in foreground blobs (`stare.vision.tracking.persons`), their training, the
appearance gate and the tracker pieces that came with them."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stare.cli.main import main
from stare.synth import SceneSpec, write_scene
from stare.vision.tracking import LiveTracker, LiveTrackerConfig
from stare.vision.tracking.appearance import appearance, distance
from stare.vision.tracking.blobs import BlobConfig, BlobDetector
from stare.vision.tracking.kalman import BoxKalman
from stare.vision.tracking.person_training import PreviewSettings, detection_scores
from stare.vision.tracking.persons import (
    PersonWindowModel,
    PersonWindows,
    candidate_windows,
    default_model_dir,
    feature_names,
    map_integral,
    suppress,
    window_features,
)

N = len(feature_names())


def _model(rng, hidden=4, **meta) -> PersonWindowModel:
    return PersonWindowModel(mean=rng.normal(size=N), scale=rng.uniform(0.5, 2, N),
                             w1=rng.normal(size=(N, hidden)), b1=rng.normal(size=hidden),
                             w2=rng.normal(size=hidden), b2=0.3, meta=dict(meta))


def test_candidates_lie_in_the_frame_and_include_the_blob():
    blob = (100.0, 50.0, 40.0, 60.0)
    c = candidate_windows(blob, (320, 180))
    assert tuple(c[0]) == blob
    assert (c[:, 0] >= 0).all() and (c[:, 1] >= 0).all()
    assert (c[:, 0] + c[:, 2] <= 320 + 1e-9).all() and (c[:, 1] + c[:, 3] <= 180 + 1e-9).all()
    assert (c[1:, 3] >= 10).all() and (c[1:, 2] <= 1.15 * 40 + 2).all()
    edge = candidate_windows((300.0, 150.0, 30.0, 40.0), (320, 180))  # at the corner
    assert (edge[:, 0] + edge[:, 2] <= 320 + 1e-9).all()


def test_features_read_the_maps_of_the_window():
    mask = np.zeros((100, 120), np.uint8)
    mask[20:80, 40:60] = 255  # a lone upright blob
    still = np.zeros_like(mask)
    still[20:50, 40:60] = 255  # its top half unchanged for a while
    integral = map_integral(mask, still, None)
    windows = np.array([[40.0, 20.0, 20.0, 60.0]])
    f = window_features(integral, windows, windows)[0]
    names = feature_names()
    assert f.shape == (N,)
    assert all(f[names.index(f"foreground_{i}_{j}")] == 1 for i in range(3) for j in range(5))
    assert f[names.index("still_0_0")] == 1 and f[names.index("still_0_4")] == 0
    assert all(f[names.index(f"moved_{i}_{j}")] == 0 for i in range(3) for j in range(5))
    assert all(f[names.index(f"foreground_{s}")] == 0 for s in ("left", "right", "above",
                                                               "below"))
    assert f[names.index("aspect")] == pytest.approx(1 / 3)
    assert f[names.index("height_in_blob")] == 1


def test_suppression_keeps_the_best_of_overlapping_windows():
    windows = np.array([[0, 0, 10, 20], [1, 0, 10, 20], [30, 0, 10, 20], [60, 0, 10, 20]],
                       float)
    scores = np.array([0.9, 0.95, 0.8, 0.5])
    assert list(suppress(windows, scores, 0.6, 0.3)) == [1, 2]
    assert list(suppress(windows, scores, 0.99, 0.3)) == []


def test_model_round_trip_and_bad_files(tmp_path):
    rng = np.random.default_rng(0)
    model = _model(rng, note="x")
    model.save(tmp_path / "m")
    back = PersonWindowModel.load(tmp_path / "m")
    x = rng.normal(size=(7, N))
    np.testing.assert_allclose(back.score(x), model.score(x))
    assert back.meta == {"note": "x"}
    assert ((model.score(x) > 0) & (model.score(x) < 1)).all()
    with pytest.raises(ValueError, match="no such file"):
        PersonWindowModel.load(tmp_path / "absent")
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    for change, message in (({"format": 99}, "format 99"), ({"kind": "svm"}, "kind"),
                            ({"features": ["a"]}, "features differ")):
        (tmp_path / "m" / "model.json").write_text(json.dumps({**doc, **change}))
        with pytest.raises(ValueError, match=message):
            PersonWindowModel.load(tmp_path / "m")
    (tmp_path / "m" / "model.json").write_text("{")
    with pytest.raises(ValueError, match="model.json: not readable JSON"):
        PersonWindowModel.load(tmp_path / "m")
    (tmp_path / "m" / "model.json").write_text(json.dumps(doc))
    np.savez(tmp_path / "m" / "arrays.npz", mean=np.zeros(3), scale=np.ones(3),
             w1=np.zeros((3, 2)), b1=np.zeros(2), w2=np.zeros(2), b2=np.zeros(1))
    with pytest.raises(ValueError, match="arrays.npz: person-window model: mean"):
        PersonWindowModel.load(tmp_path / "m")


def test_the_shipped_model_loads():
    model = PersonWindowModel.load(default_model_dir())
    assert model.meta["test_scores"]["windows"]["recall"] > \
        model.meta["test_scores"]["blobs"]["recall"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("persons")
    return write_scene(out / "SYNTH_3_000", SceneSpec(seconds=8, seed=3))


def test_person_windows_find_more_people_than_blob_boxes(scene):
    finder = PersonWindows(PersonWindowModel.load(default_model_dir()))
    got = detection_scores(scene.prefix, scene.video, finder, settings=PreviewSettings())
    assert got["truth"] > 100
    blobs, windows = got["blobs"], got["windows"]
    assert windows["found"] > blobs["found"]
    assert windows["found"] / got["truth"] > 0.6
    assert windows["found"] / windows["boxes"] > blobs["found"] / blobs["boxes"]


def test_train_persons_cli_writes_a_model_the_tracker_loads(scene, tmp_path, capsys):
    out = tmp_path / "model"
    assert main(["train-persons", "--data", str(scene.prefix), "--test", str(scene.prefix),
                 "--out", str(out), "--hidden", "4", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "windows  found" in printed and "wrote" in printed
    model = PersonWindowModel.load(out)
    assert model.w1.shape == (N, 4) and model.meta["data"] == ["SYNTH_3_000"]
    LiveTracker(LiveTrackerConfig(person_model=str(out)))
    assert main(["train-persons", "--data", str(tmp_path / "nothing"), "--out",
                 str(out)]) == 2
    assert "train-persons: error:" in capsys.readouterr().err


def test_blob_detector_marks_moved_pixels():
    det = BlobDetector(BlobConfig(bootstrap_frames=0))
    a = np.full((40, 50, 3), 100, np.uint8)
    b = a.copy()
    b[10:20, 10:20] = 160
    det.detect(a)
    assert not det.moved.any()
    det.detect(b)
    assert det.moved[10:20, 10:20].all() and det.moved.sum() == 100 * 255


def test_hold_size_stops_the_size_trend():
    kf = BoxKalman((0, 0, 20, 40))
    for k in range(1, 6):
        kf.predict()
        kf.update((0, 0, 20, 40 - 4 * k))  # shrinking
    kf.hold_size()
    h = kf.box_xywh[3]
    for _ in range(10):
        kf.predict()
    assert kf.box_xywh[3] == pytest.approx(h)


def test_appearance_distance():
    frame = np.zeros((60, 40, 3), np.uint8)
    frame[:30] = (200, 30, 30)
    frame[30:] = (30, 30, 200)
    mask = np.full((60, 40), 255, np.uint8)
    a = appearance(frame, mask, (0, 0, 40, 60))
    assert a.shape == (2, 512) and np.allclose(a.sum(axis=1), 1)
    assert distance(a, a) == pytest.approx(0, abs=1e-6)
    other = appearance(frame[:, :, ::-1].copy(), mask, (0, 0, 40, 60))
    assert distance(a, other) == pytest.approx(1, abs=1e-3)
    assert appearance(frame, np.zeros_like(mask), (0, 0, 40, 60)) is None


def _handover_frames(n=90, start=15, swap=50):
    """An empty view, then from frame ``start`` a tall figure walking to the right; from
    frame ``swap`` on, someone with other colours walks on from the same place (no
    frame in between)."""
    rng = np.random.default_rng(1)
    background = cv2.GaussianBlur(rng.integers(70, 110, (120, 200, 3), dtype=np.uint8),
                                  (5, 5), 0)
    for f in range(n):
        frame = background.astype(np.float32)
        x = 20 + f - start
        if f < start:
            x = -100  # off the view
        top, bottom = ((200, 40, 40), (40, 40, 200)) if f < swap else \
            ((40, 200, 40), (200, 200, 40))
        if x >= 0:
            frame[30:60, x:x + 14] = top
            frame[60:90, x:x + 14] = bottom
        frame += rng.normal(0, 2.0, frame.shape)
        yield np.clip(frame, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("gate", "ids"), [(0.66, 2), (1.0, 1)])
def test_someone_else_in_a_tracks_place_gets_a_new_id(gate, ids):
    config = LiveTrackerConfig.blob_boxes(
        blobs=BlobConfig(bootstrap_frames=10, min_area_px=50), min_travel=0.0,
        appearance_gate=gate)
    tracker = LiveTracker(config)
    seen = set()
    for f, frame in enumerate(_handover_frames()):
        seen.update(s.track_id for s in tracker.update(frame, f))
    assert len(seen) == ids, seen


def test_tracker_config_checks_the_new_settings():
    for bad, message in (({"person_threshold": 1.0}, "person_threshold"),
                         ({"person_overlap": 1.0}, "person_overlap"),
                         ({"appearance_gate": 0.0}, "appearance_gate"),
                         ({"appearance_frames": 0}, "appearance_frames"),
                         ({"person_model": ""}, "person_model")):
        with pytest.raises(ValueError, match=message):
            LiveTrackerConfig(**bad)
    assert LiveTrackerConfig.with_person_model("none").person_model is None
    assert LiveTrackerConfig.with_person_model("").person_model == str(default_model_dir())
