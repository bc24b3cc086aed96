"""Evaluation from pixels (stare.evaluation.pixels, `stare eval --clips`) on a tiny clip."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from stare.cli.main import main
from stare.evaluation.inputs import EvaluationError
from stare.evaluation.pixel_features import PixelSettings, extract_clip
from stare.evaluation.pixels import DEFAULT_MODEL, PixelDetectorHandler, evaluate_pixels
from stare.synth import SceneSpec, write_scene
from stare.virat import TERMINALS, load_clip

ROOT = Path(__file__).resolve().parent.parent
GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
PIPELINE = ROOT / "pipelines" / "virat-synthetic.yaml"
POLICIES = ("mmia", "mea", "all", "random", "round-robin")


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pixclips")
    write_scene(out / "SYNTH_5_000", SceneSpec(width=640, height=360, seconds=4.0, seed=5))
    return out


@pytest.fixture(scope="module")
def model(clip_dir, tmp_path_factory) -> Path:
    if (DEFAULT_MODEL / "model.json").is_file():
        return DEFAULT_MODEL
    # No shipped model: a tiny one trained on the clip itself (the test checks plumbing).
    from stare.vision.detectors import read_clip_steps, save_detector, train_detector
    from stare.vision.features import FeatureConfig

    features = FeatureConfig(hog_words=8, flow_words=8, window_steps=2)
    tracks = read_clip_steps(clip_dir / "SYNTH_5_000", features, TERMINALS)
    out = tmp_path_factory.mktemp("model") / "tiny"
    save_detector(train_detector("svm", tracks, TERMINALS, features, seed=0), out)
    return out


@pytest.fixture(scope="module")
def report(clip_dir, model) -> dict:
    return evaluate_pixels(clip_dir, GRAMMARS, POLICIES, seeds=1, model=model, max_states=64,
                           progress=False)


def _reproducible(report: dict) -> dict:
    out = json.loads(json.dumps(report))
    out.pop("extraction")
    for entry in out["policies"].values():
        entry.pop("cpu")
    return out


def test_report_has_every_field_for_every_policy(report):
    grammars = report["settings"]["grammars"]
    assert set(grammars) == {"collection", "delivery", "other"}
    assert list(report["policies"]) == list(POLICIES)
    for policy, entry in report["policies"].items():
        mean = entry["mean"]
        assert set(mean["auc"]) == set(grammars), policy
        for key in ("macro", "accuracy", "observed_fraction", "mean_steps_to_confident",
                    "n_tracks", "detector_calls", "track_steps", "detector_top1"):
            assert mean[key] is not None, (policy, key)
        assert 0.0 <= mean["macro"] <= 1.0 and 0.0 <= mean["accuracy"] <= 1.0
        assert mean["n_tracks"] == report["clips"][0]["n_tracks"] > 0
        cpu = entry["cpu"]
        assert cpu["detector_s"] >= 0 and cpu["features_s"] > 0
        assert cpu["total_s"] == pytest.approx(cpu["detector_s"] + cpu["features_s"])
    assert report["settings"]["confusion"] in ("model", "identity")
    assert report["extraction"]["crops"] > 0


def test_all_observes_every_track_step_and_calls_are_observations(report):
    track_steps = report["clips"][0]["track_steps"]
    every = report["policies"]["all"]["mean"]
    assert every["detector_calls"] == every["track_steps"] == track_steps
    assert every["observed_fraction"] == 1.0
    for policy, entry in report["policies"].items():
        seed = entry["per_seed"][0]
        observed = sum(t["n_observed"] for t in seed["tracks"])
        assert seed["detector_calls"] == observed, policy
        assert seed["missing_crops"] == 0
    # Features are charged per observed crop: `all` pays for every crop cached.
    assert report["policies"]["all"]["cpu"]["features_s"] == pytest.approx(
        report["extraction"]["features_cpu_s"])
    assert report["policies"]["mmia"]["cpu"]["features_s"] < \
        report["policies"]["all"]["cpu"]["features_s"]


def test_mmia_budget_one_observes_at_most_one_track_per_step(clip_dir, model, monkeypatch):
    chosen: list[int] = []
    original = PixelDetectorHandler.on_decision

    def spy(self, decision, tracks):
        chosen.append(len(decision.chosen_track_ids))
        return original(self, decision, tracks)

    monkeypatch.setattr(PixelDetectorHandler, "on_decision", spy)
    r = evaluate_pixels(clip_dir, GRAMMARS, ["mmia"], budget=1, seeds=1, model=model,
                        max_states=64, progress=False)
    assert chosen and max(chosen) <= 1
    assert r["policies"]["mmia"]["mean"]["detector_calls"] == sum(chosen)


def test_phase_weight_reaches_mmia_only(report, clip_dir, model, monkeypatch, tmp_path):
    import stare.evaluation.pixels as module

    made: list[tuple[str, float]] = []
    original = module.make_policy

    def spy(name, **kwargs):
        made.append((name, kwargs.get("phase_weight", 0.0)))
        return original(name, **kwargs)

    monkeypatch.setattr(module, "make_policy", spy)
    weighted = evaluate_pixels(clip_dir, GRAMMARS, ["mmia", "random"], seeds=1, model=model,
                               max_states=64, progress=False, phase_weight=0.5)
    assert set(made) == {("mmia", 0.5), ("random", 0.0)}
    assert weighted["settings"]["phase_weight"] == 0.5
    assert report["settings"]["phase_weight"] == 0.0
    first, second = _reproducible(report), _reproducible(weighted)
    assert second["policies"]["random"] == first["policies"]["random"]
    with pytest.raises(EvaluationError, match="phase_weight"):
        evaluate_pixels(clip_dir, GRAMMARS, ["mmia"], seeds=1, model=model, progress=False,
                        phase_weight=-1.0)
    made.clear()
    assert main(["eval", "--clips", str(clip_dir), "--pipeline", str(PIPELINE), "--model",
                 str(model), "--policies", "mmia", "--seeds", "1", "--phase-weight", "0.25",
                 "--no-progress", "--out", str(tmp_path / "out")]) == 0
    assert made == [("mmia", 0.25)] * len(made) and made
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["settings"]["phase_weight"] == 0.25


def test_two_runs_give_the_same_numbers(report, clip_dir, model):
    again = evaluate_pixels(clip_dir, GRAMMARS, ["mmia", "random"], seeds=1, model=model,
                            max_states=64, progress=False)
    first, second = _reproducible(report), _reproducible(again)
    assert second["clips"] == first["clips"]
    for policy in ("mmia", "random"):
        assert second["policies"][policy] == first["policies"][policy]


def test_detector_state_follows_the_observations_as_the_services_do(clip_dir, model):
    """The cached descriptors, driven by an observation pattern, give exactly what the
    ePTZ cropper's crops fed to the detector service's per-track state give."""
    from stare.loop.cropper import Cropper
    from stare.schemas.messages import AttentionDecision, Image
    from stare.services.eptz import EptzConfig
    from stare.vision.detectors import TrackActionDetector, load_detector

    detector = load_detector(model, TERMINALS)
    clip = load_clip(clip_dir / "SYNTH_5_000")
    settings = PixelSettings(crop_quality=None)
    cf = extract_clip(clip, clip_dir / "SYNTH_5_000.mp4", detector.features, settings)
    track_id = max(cf.activities, key=lambda i: sum(i in {t.track_id for t in s.tracks}
                                                     for s in cf.steps))
    steps = [s.step for s in cf.steps if track_id in {t.track_id for t in s.tracks}]
    assert len(steps) >= 5
    pattern = {steps[0], steps[1], steps[3], steps[4]}  # runs (flow kept) and a gap

    crops: list = []
    cropper = Cropper(EptzConfig(crop_encoding="bgr8"), lambda k, m: crops.append(m),
                      lambda *a: None)
    handler = PixelDetectorHandler(detector, cf, "cam")
    ours, theirs = {}, {}
    capture = cv2.VideoCapture(str(clip_dir / "SYNTH_5_000.mp4"))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    window = TrackActionDetector(detector)
    for msg in cf.steps:
        chosen = [track_id] if msg.step in pattern else []
        decision = AttentionDecision(camera_id="cam", step=msg.step, t_ns=0, policy="test",
                                     budget=1, chosen_track_ids=chosen)
        handler.on_tracks(msg)
        for out in handler.on_decision(decision, msg):
            ours[msg.step] = np.array(out.likelihoods)
        cropper.on_tracks(msg)
        cropper.on_decision(decision)
        crops.clear()
        for index in range(msg.frame_start, min(msg.frame_end, len(frames))):
            image = frames[index]
            cropper.on_frame(Image(camera_id="cam", step=msg.step, t_ns=0, frame_index=index,
                                   region_xywh_px=(0, 0, image.shape[1], image.shape[0]),
                                   width_px=image.shape[1], height_px=image.shape[0],
                                   encoding="bgr8", data=image.tobytes(), zoom=1.0))
        if chosen:
            pixels = [np.frombuffer(m.data, np.uint8).reshape(m.height_px, m.width_px, 3)
                      for m in crops]
            theirs[msg.step] = window.update(pixels, [m.frame_index for m in crops])
    assert sorted(ours) == sorted(theirs) == sorted(pattern)
    for step in pattern:
        np.testing.assert_allclose(ours[step], theirs[step], rtol=1e-9, atol=1e-12)


def test_live_tracks_run_and_report_matches(clip_dir, model):
    r = evaluate_pixels(clip_dir, GRAMMARS, ["mmia", "all"], seeds=1, model=model,
                        tracks="live", max_states=64, progress=False)
    clip = r["clips"][0]
    assert clip["tracks"] == "live" and clip["n_tracks"] > 0
    assert clip["matched_tracks"] + clip["unmatched_tracks"] == clip["n_tracks"]
    assert 0 < clip["people_matched"] <= clip["n_people"]
    every = r["policies"]["all"]["mean"]
    assert every["detector_calls"] == clip["track_steps"]
    assert len(clip["matches"]) == clip["n_tracks"]
    unmatched = {int(t) for t, p in clip["matches"].items() if p is None}
    seed = r["policies"]["all"]["per_seed"][0]
    assert seed["unmatched_calls"] == sum(t["n_observed"] for t in seed["tracks"]
                                          if t["track_id"] in unmatched)
    for t in seed["tracks"]:  # unmatched tracks are scored as `other`
        if t["track_id"] in unmatched:
            assert t["activity"] == "other"
    assert r["policies"]["mmia"]["mean"]["n_tracks"] == clip["n_tracks"]


def test_cli_from_pixels_writes_report_and_roc(clip_dir, model, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["eval", "--pipeline", str(PIPELINE), "--clips", str(clip_dir),
                   "--model", str(model), "--policies", "mmia,all", "--seeds", "1",
                   "--out", str(out), "--no-progress"])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    report = json.loads((out / "report.json").read_text())
    assert set(report["policies"]) == {"mmia", "all"}
    assert report["settings"]["max_states"] == 64  # from the pipeline's parser node
    assert (out / "roc.png").stat().st_size > 0
    assert "detector CPU s" in printed.out and "mmia" in printed.out


def _error(argv: list[str], capsys) -> str:
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith("stare eval: error: ") and len(err.strip().splitlines()) == 1
    return err


def test_cli_bad_inputs_name_the_file(clip_dir, model, tmp_path, capsys):
    base = ["--pipeline", str(PIPELINE), "--policies", "mmia", "--seeds", "1", "--no-progress",
            "--out", str(tmp_path / "out")]
    no_video = tmp_path / "novideo"
    no_video.mkdir()
    for f in clip_dir.glob("SYNTH_5_000.viratdata.*"):
        shutil.copy(f, no_video / f.name)
    err = _error(["eval", "--clips", str(no_video), *base], capsys)
    assert "no video for clip" in err and str(no_video / "SYNTH_5_000") in err

    broken = tmp_path / "broken"
    shutil.copytree(no_video, broken)
    (broken / "SYNTH_5_000.mp4").write_bytes(b"not a video at all" * 100)
    err = _error(["eval", "--clips", str(broken), *base], capsys)
    assert str(broken / "SYNTH_5_000.mp4") in err

    other = tmp_path / "other-model"
    shutil.copytree(model, other)
    meta = json.loads((other / "model.json").read_text())
    meta["terminals"] = list(reversed(meta["terminals"]))
    (other / "model.json").write_text(json.dumps(meta))
    err = _error(["eval", "--clips", str(clip_dir), "--model", str(other), *base], capsys)
    assert str(other / "model.json") in err and "terminals" in err

    err = _error(["eval", *base], capsys)
    assert "--clips" in err
    err = _error(["eval", "--clips", str(clip_dir), "--via-zenoh", *base], capsys)
    assert "--via-zenoh" in err
    err = _error(["eval", "--clips", str(clip_dir), "--pipeline", str(tmp_path / "no.yaml"),
                  "--policies", "mmia", "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert str(tmp_path / "no.yaml") in err


