"""``stare train-detector`` on a generated clip: scores printed, a loadable model written."""

import json

import pytest

from stare.cli.main import main
from stare.cli.train import KINDS
from stare.parsing.observations import read_confusion
from stare.virat import TERMINALS
from stare.vision.detectors import KINDS as DETECTOR_KINDS
from stare.vision.detectors import load_detector


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from stare.synth import SceneSpec, write_scene

    out = tmp_path_factory.mktemp("train")
    write_scene(out / "SYNTH_6_000", SceneSpec(width=640, height=360, seconds=8, seed=(6, 0),
                                               people=3, walkers=1))
    return out


def test_kinds_match():
    assert KINDS == DETECTOR_KINDS


def test_trains_prints_scores_and_writes_a_model(data, tmp_path, capsys):
    out = tmp_path / "models" / "tiny"
    status = main(["train-detector", "--data", str(data), "--detector", "svm", "--out",
                   str(out), "--words", "8", "--window-steps", "1", "--no-progress",
                   "--position-std", "0", "--position-std", "6"])
    text = capsys.readouterr()
    assert status == 0, text.err
    assert "svm on its training steps (every std): top-1 accuracy" in text.out
    assert "svm on the held-out persons" in text.out
    assert "confusion (rows: reported, columns: true)" in text.out
    assert "precision" in text.out and "recall" in text.out
    detector = load_detector(out)
    assert detector.kind == "svm" and detector.features.hog_words == 8
    confusion = read_confusion(out / "confusion.csv", TERMINALS)
    assert confusion.shape == (7, 7) and (confusion > 0).all()
    meta = json.loads((out / "model.json").read_text())
    assert meta["training"]["train_clips"] == ["SYNTH_6_000"]
    assert meta["training"]["position_std_px"] == [0.0, 6.0]
    train, held = meta["training"]["train"]["steps"], meta["training"]["held_out"]["steps"]
    assert train > held > 0  # the held-out persons are in neither copy of the training set
    assert 0 <= meta["training"]["held_out"]["accuracy"] <= 1


def test_bad_data_exits_2_naming_it(tmp_path, capsys):
    assert main(["train-detector", "--data", str(tmp_path), "--detector", "hmm", "--out",
                 str(tmp_path / "m")]) == 2
    assert f"{tmp_path}: no clips" in capsys.readouterr().err


def test_a_clip_without_video_exits_2_naming_it(data, tmp_path, capsys):
    for f in data.glob("SYNTH_6_000.viratdata.*"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    assert main(["train-detector", "--data", str(tmp_path), "--detector", "svm", "--out",
                 str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "stare train-detector: error: no video for clip" in err and "SYNTH_6_000.mp4" in err


def test_unknown_detector_is_a_usage_error(data, tmp_path):
    assert main(["train-detector", "--data", str(data), "--detector", "cnn", "--out",
                 str(tmp_path / "m")]) == 2
