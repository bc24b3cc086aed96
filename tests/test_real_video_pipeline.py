"""pipelines/real-video.yaml: it validates with a source set, refuses to start without
one, and its tracker node, fed the previews its ingest node makes, follows the people of
a few frames of real footage (TUD-Stadtmitte, ``../shared/data/mot15``; that part is
skipped where the folder is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stare.services.pipeline import (
    PipelineError,
    apply_sets,
    check_keys,
    check_parameters,
    config_class,
    load_pipeline,
    node_argv,
)
from stare.services.runtime.config import load_config

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = ROOT / "pipelines" / "real-video.yaml"
SEQUENCE = ROOT / ".." / "shared" / "data" / "mot15" / "TUD-Stadtmitte"


def _pipeline(*sets: str):
    return apply_sets(load_pipeline(PIPELINE), list(sets))


def test_the_real_video_pipeline_is_complete_once_given_a_source():
    pipeline = _pipeline("ingest.source=clip.mp4")
    assert check_keys(pipeline) == []
    check_parameters(pipeline)
    assert pipeline.node("tracker").parameters["detector"] == "ssd"
    assert {n.service for n in pipeline.nodes} == {
        "ingest", "tracker", "eptz", "detector", "parser", "attention", "recorder", "viewer"}


def test_without_a_source_it_says_what_to_set():
    with pytest.raises(PipelineError, match="--source is required"):
        check_parameters(_pipeline())


def test_its_tracker_follows_real_people_on_its_ingests_previews():
    if not (SEQUENCE / "seqinfo.ini").is_file():
        pytest.skip(f"real footage absent: {SEQUENCE.resolve()} (MOTChallenge TUD-Stadtmitte, "
                    f"../shared/data/mot15 from the project root)")
    from stare.evaluation.mot import MotAccumulator, summarize
    from stare.evaluation.motchallenge import load_sequence
    from stare.services.tracker import make_tracker
    from stare.vision.previews import PreviewSettings, previews

    pipeline = _pipeline(f"ingest.source={SEQUENCE / 'TUD-Stadtmitte.mp4'}")
    ingest = pipeline.node("ingest").parameters
    node = pipeline.node("tracker")
    tracker = make_tracker(load_config(config_class("tracker"),
                                       node_argv(node, pipeline.camera), env={}))
    seq = load_sequence(SEQUENCE)
    settings = PreviewSettings(scale=ingest["preview_scale"], every=ingest["preview_every"],
                               step_frames=ingest["step_frames"],
                               jpeg_quality=ingest["preview_quality"])
    acc = MotAccumulator(0.5)
    for index, preview, scale in previews(seq.frames, settings, max_frames=30):
        states = tracker.update(preview, index, scale=scale)
        acc.update(index, seq.truth.boxes_at(index), states)
    scores = summarize({"s": acc}, overall=False)["s"]
    # 30 frames at half size, every frame previewed, the network on every 2nd (24 Dec:
    # recall 0.749, precision 0.914; every 2nd previewed: 0.702, 0.924): most people
    # found, few false boxes
    assert scores.recall >= 0.70 and scores.precision >= 0.88
