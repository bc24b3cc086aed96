"""Action detectors retrained from a generated clip: predictions, storage, refusals."""

import json
import shutil

import numpy as np
import pytest

from stare.parsing.observations import read_confusion
from stare.virat import TERMINALS
from stare.vision.detectors import (
    FORMAT,
    VERSION,
    ModelError,
    TrackActionDetector,
    evaluate,
    load_detector,
    read_clip_steps,
    save_detector,
    train_detector,
)
from stare.vision.features import FeatureConfig

FEATURES = FeatureConfig(hog_words=12, flow_words=12, window_steps=1)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from stare.synth import SceneSpec, write_scene

    out = tmp_path_factory.mktemp("clip")
    spec = SceneSpec(width=640, height=360, seconds=10, seed=(3, 0), people=3, walkers=1)
    return write_scene(out / "SYNTH_3_000", spec).files.prefix


@pytest.fixture(scope="module")
def tracks(clip):
    return read_clip_steps(clip, FEATURES, TERMINALS)


@pytest.fixture(scope="module")
def models(tracks):
    return {kind: train_detector(kind, tracks, TERMINALS, FEATURES, seed=0)
            for kind in ("svm", "hmm")}


def test_clip_steps_are_labelled_per_step(clip, tracks):
    from stare.virat import load_clip

    truth = load_clip(clip)
    assert tracks and len({t.track_id for t in tracks}) == len(tracks)
    for ts in tracks[:3]:
        symbols = truth.symbols(ts.track_id)
        assert ts.steps == sorted(symbols)
        assert [TERMINALS[i] for i in ts.labels] == [symbols[s] for s in ts.steps]
        assert all(d.shape[1] == FEATURES.descriptor_size and 1 <= len(d) <= 15
                   for d in ts.descriptors)
    assert len({label for ts in tracks for label in ts.labels}) >= 3


@pytest.mark.parametrize("kind", ["svm", "hmm"])
def test_trained_model_beats_chance_on_its_training_steps(kind, models, tracks):
    labels = np.array([label for ts in tracks for label in ts.labels])
    majority = np.bincount(labels).max() / len(labels)
    scores = evaluate(models[kind], tracks)
    assert scores.n == len(labels)
    chance = majority if kind == "svm" else 1.0 / len(np.unique(labels))
    assert scores.accuracy > chance, (scores.accuracy, chance)


@pytest.mark.parametrize("kind", ["svm", "hmm"])
def test_likelihoods_sum_to_one_above_the_floor(kind, models, tracks):
    det = models[kind]
    for ts in tracks[:2]:
        for d in ts.descriptors[:5]:
            v = det.likelihoods([d])
            assert v.shape == (len(TERMINALS),)
            assert v.sum() == pytest.approx(1.0) and v.min() >= det.floor - 1e-12
    with pytest.raises(ValueError, match="at least one crop"):
        det.likelihoods([])


@pytest.mark.parametrize("kind", ["svm", "hmm"])
def test_saved_model_loads_and_predicts_the_same(kind, models, tracks, tmp_path):
    det = models[kind]
    confusion = np.full((7, 7), 0.05) + np.eye(7) * 0.65
    out = save_detector(det, tmp_path / kind, confusion=confusion, training={"note": "test"})
    meta = json.loads((out / "model.json").read_text())
    assert meta["format"] == FORMAT and meta["version"] == VERSION
    assert meta["terminals"] == list(TERMINALS) and meta["detector"] == kind
    back = load_detector(out)
    assert type(back) is type(det) and back.terminals == TERMINALS
    d = tracks[0].descriptors[:2]
    np.testing.assert_allclose(back.likelihoods(d), det.likelihoods(d), rtol=1e-9)
    np.testing.assert_allclose(read_confusion(out / "confusion.csv", TERMINALS), confusion,
                               atol=1e-8)
    with np.load(out / "arrays.npz", allow_pickle=False) as npz:
        assert all(npz[n].dtype != object for n in npz.files)


def test_track_detector_runs_on_crops(clip, models):
    import cv2

    from stare.virat import load_clip
    from stare.vision.windows import crop_window, propose_window

    person_id, person = next(iter(load_clip(clip).person_tracks().items()))
    cap = cv2.VideoCapture(str(clip.with_name(clip.name + ".mp4")))
    crops, frames = [], []
    for f in range(person.first_frame + 15):
        ok, frame = cap.read()
        assert ok
        box = person.box_at(f)
        if f >= person.first_frame and box is not None and box[2] > 0:
            window = propose_window(box, 0.0, (frame.shape[1], frame.shape[0]))
            crops.append(crop_window(frame, window))
            frames.append(f)
    cap.release()
    window = TrackActionDetector(models["svm"])
    v = window.update(crops[:8], frames[:8])
    w = window.update(crops[8:], frames[8:])
    assert window.calls == 2 and v.sum() == pytest.approx(1) and w.sum() == pytest.approx(1)
    with pytest.raises(ValueError, match="frames must increase"):
        window.update(crops[:1], frames[:1])
    del person_id


@pytest.fixture
def saved(models, tmp_path):
    return save_detector(models["svm"], tmp_path / "m")


def edit_json(path, **changes):
    meta = json.loads((path / "model.json").read_text())
    meta.update(changes)
    (path / "model.json").write_text(json.dumps(meta))


def test_other_version_is_refused_naming_the_file(saved):
    for version in (VERSION + 1, 0, "2"):
        edit_json(saved, version=version)
        with pytest.raises(ModelError, match=rf"model\.json: model format version "
                                             rf"{version!r}.*reads versions 1 and 2.*retrain"):
            load_detector(saved)


def test_a_version_1_model_loads_with_the_signed_flow_off(tracks, tmp_path):
    """Version 1 had no signed mean flow (its descriptors lacked it): such a model loads
    with motion_cells 0 and segments 1 and predicts what it did."""
    import dataclasses

    from stare.vision.detectors import TrackSteps

    old = dataclasses.replace(FEATURES, motion_cells=0, segments=1)
    start = FEATURES.hog_size + FEATURES.flow_size  # the version-1 descriptors: no motion
    motion = np.arange(start, start + FEATURES.motion_size)
    steps = [TrackSteps(t.clip, t.track_id, t.steps, t.labels,
                        [np.delete(d, motion, axis=1) for d in t.descriptors])
             for t in tracks]
    assert steps[0].descriptors[0].shape[1] == old.descriptor_size
    det = train_detector("svm", steps, TERMINALS, old, seed=0)
    out = save_detector(det, tmp_path / "v1")
    meta = json.loads((out / "model.json").read_text())
    for name in ("motion_cells", "segments"):
        del meta["features"][name]
    edit_json(out, version=1, features=meta["features"])
    back = load_detector(out)
    assert back.features == old and back.features.descriptor_size == old.descriptor_size
    d = steps[0].descriptors[:2]
    np.testing.assert_allclose(back.likelihoods(d), det.likelihoods(d), rtol=1e-12)
    with pytest.raises(ModelError, match="shape"):  # the same arrays called version 2
        edit_json(out, version=2)
        load_detector(out)


def test_other_terminals_are_refused(saved):
    with pytest.raises(ModelError, match=r"model\.json: the model's terminals"):
        load_detector(saved, ("a", "b"))
    edit_json(saved, terminals=list(reversed(TERMINALS)))
    with pytest.raises(ModelError, match="retrain it for these terminals"):
        load_detector(saved)


def test_missing_and_foreign_files_are_refused(saved, tmp_path):
    with pytest.raises(ModelError, match=r"nowhere.model\.json: model file not found"):
        load_detector(tmp_path / "nowhere")
    gone = tmp_path / "gone"
    shutil.copytree(saved, gone)
    (gone / "arrays.npz").unlink()
    with pytest.raises(ModelError, match=r"arrays\.npz: arrays file not found"):
        load_detector(gone)
    edit_json(saved, format="something-else")
    with pytest.raises(ModelError, match="not a stare-action-detector model"):
        load_detector(saved)


def test_pickled_or_tampered_arrays_are_refused(saved):
    arrays = dict(np.load(saved / "arrays.npz", allow_pickle=False))
    np.savez(saved / "arrays.npz", **{**arrays, "coef": np.array([object()], dtype=object)})
    with pytest.raises(ModelError, match="'coef.npy' holds Python objects \\(never unpickled\\)"):
        load_detector(saved)
    np.savez(saved / "arrays.npz", **{**arrays, "coef": arrays["coef"][:, :3]})
    with pytest.raises(ModelError, match="array 'coef' has shape"):
        load_detector(saved)
