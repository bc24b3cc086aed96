"""``stare run PIPELINE --replay FILE``: which nodes the replay replaces and what it waits for.

The end-to-end check (decisions identical to a live run) is in tests/test_replay.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from zenoh_fixtures import ROOT

from stare.services.pipeline import (
    PipelineError,
    apply_sets,
    check_parameters,
    load_pipeline,
    node_argv,
)
from stare.services.pipeline_edits import REPLAY_ID, replay_into, without_nodes

PIPELINES = ROOT / "pipelines"


def test_the_annotation_source_is_replaced_and_the_rest_waited_for(tmp_path):
    pipeline = replay_into(apply_sets(load_pipeline(PIPELINES / "demo.yaml"), []),
                           [tmp_path / "a.mcap"])
    services = [n.service for n in pipeline.nodes]
    assert "annotations" not in services and pipeline.source == REPLAY_ID
    replay = pipeline.node(REPLAY_ID)
    assert replay.parameters["recording"] == [str((tmp_path / "a.mcap").resolve())]
    assert replay.parameters["lockstep"] is True  # the demo's annotations run in lockstep
    assert replay.parameters["wait_for"] == sorted(set(services) - {"replay"})
    assert replay.parameters["parser_shards"] == services.count("parser")
    check_parameters(pipeline)  # every parameter is a valid replay setting
    assert node_argv(replay).count("--recording") == 1


def test_the_pixel_source_side_is_replaced_whole(tmp_path):
    pipeline = replay_into(load_pipeline(PIPELINES / "virat-synthetic.yaml"),
                           [tmp_path / "a.mcap", tmp_path / "b.mcap"])
    services = {n.service for n in pipeline.nodes}
    assert not services & {"ingest", "tracker"}
    replay = pipeline.node(REPLAY_ID)
    assert replay.parameters["lockstep"] is True  # the tracker's default
    assert replay.parameters["parser_shards"] == 2
    assert "stare/cam0/frames" in replay.writes and "stare/cam0/tracks" in replay.writes
    for node in pipeline.nodes:  # nobody waits for a service that is not started
        assert not {"ingest", "tracker"} & set(node.parameters.get("wait_for") or ())


def _recording(path: Path, *kinds: str) -> Path:
    """A tiny recording with one message on each of ``kinds`` (crops, frames) of cam0."""
    from stare.schemas import codec, keys
    from stare.schemas.messages import Image
    from stare.services.recorder import McapFile

    out = McapFile(path, 1024 * 1024)
    for kind in kinds:
        key = keys.crops("cam0", 1) if kind == "crops" else keys.frames("cam0")
        msg = Image(camera_id="cam0", step=0, t_ns=1, frame_index=0,
                    region_xywh_px=(0.0, 0.0, 8.0, 8.0), width_px=8, height_px=8,
                    encoding="jpeg", data=b"x")
        out.write(key, codec.encode(msg), 1, 1)
    out.finish()
    return path


def test_a_recording_with_crops_but_no_frames_replays_the_crops_in_the_croppers_place(
        tmp_path):
    pixels = apply_sets(load_pipeline(PIPELINES / "virat-synthetic.yaml"), [])
    crops = replay_into(pixels, [_recording(tmp_path / "crops.mcap", "crops")])
    assert "eptz" not in [n.service for n in crops.nodes]
    replay = crops.node(REPLAY_ID)
    assert replay.parameters["keys"] == ["stare/*/tracks", "stare/*/preview", "stare/*/crops/*"]
    assert "eptz" not in replay.parameters["wait_for"]
    check_parameters(crops)
    frames = replay_into(pixels, [_recording(tmp_path / "all.mcap", "crops", "frames")])
    assert "eptz" in [n.service for n in frames.nodes]  # it crops the replayed frames live
    assert "keys" not in frames.node(REPLAY_ID).parameters


def test_the_replay_logs_in_as_the_source_it_replaces(tmp_path):
    pipeline = replay_into(load_pipeline(PIPELINES / "secure-example.yaml"),
                           [tmp_path / "a.mcap"])
    users = pipeline.security.auth.users
    assert REPLAY_ID in users and "annotations" not in users
    assert users[REPLAY_ID].user == "annotations"  # the ACL lets that user publish tracks
    pipeline.security.check_nodes(n.id for n in pipeline.nodes)


def test_a_pipeline_without_a_source_side_is_refused(tmp_path):
    pipeline = load_pipeline(PIPELINES / "demo.yaml")
    rest = pipeline.__class__(tuple(n for n in pipeline.nodes if n.service != "annotations"),
                              "parser", pipeline.camera, pipeline.path)
    with pytest.raises(PipelineError, match="replaces the source side"):
        replay_into(rest, [Path("a.mcap")])
    with pytest.raises(PipelineError, match="at least one recording"):
        replay_into(pipeline, [])


def test_a_node_left_out_is_no_longer_waited_for():
    pipeline = apply_sets(load_pipeline(PIPELINES / "demo.yaml"), [])
    lean = without_nodes(pipeline, ["viewer", "recorder"])
    assert {n.id for n in lean.nodes} == {n.id for n in pipeline.nodes} - {"viewer", "recorder"}
    assert lean.node("annotations").parameters["wait_for"] == [
        "attention", "simdetector", "parser"]
    check_parameters(lean)
    with pytest.raises(PipelineError, match="that node is the source"):
        without_nodes(pipeline, ["annotations"])
    with pytest.raises(PipelineError, match="no node 'viewr'; nodes: annotations"):
        without_nodes(pipeline, ["viewr"])


def test_paths_in_the_file_are_relative_to_it_and_set_paths_to_the_working_directory(
        tmp_path, monkeypatch):
    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "p.yaml").write_text(
        "nodes:\n"
        "  - {id: annotations, service: annotations, parameters: {annotations: clips}}\n"
        "  - {id: recorder, service: recorder, parameters: {out: ../rec}}\n"
        "  - {id: viewer, service: viewer, parameters: {save: view.rrd}}\n"
        "  - {id: replay, service: replay, parameters: {recording: [a.mcap, b.mcap]}}\n")
    monkeypatch.chdir(tmp_path)
    pipeline = load_pipeline("conf/p.yaml")
    conf = tmp_path.resolve() / "conf"
    assert pipeline.node("annotations").parameters["annotations"] == str(conf / "clips")
    assert pipeline.node("recorder").parameters["out"] == str(tmp_path.resolve() / "rec")
    assert pipeline.node("viewer").parameters["save"] == str(conf / "view.rrd")
    assert pipeline.node("replay").parameters["recording"] == [str(conf / "a.mcap"),
                                                               str(conf / "b.mcap")]
    pipeline = apply_sets(pipeline, ["viewer.save=out/v.rrd"])
    assert pipeline.node("viewer").parameters["save"] == str(tmp_path.resolve() / "out/v.rrd")
