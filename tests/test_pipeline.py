"""Pipeline files (stare.services.pipeline) and ``stare run`` (stare.services.launcher.run)."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from zenoh_fixtures import ROOT, child_env, stop_process

from stare.services.launcher.run import Launcher
from stare.services.pipeline import (
    SERVICES,
    Node,
    Pipeline,
    PipelineError,
    apply_sets,
    check_keys,
    check_parameters,
    keys_intersect,
    load_pipeline,
    node_argv,
    parse_pipeline,
)

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


# --- the pipeline file ------------------------------------------------------------------


def test_every_consumed_key_has_a_producer_and_every_service_exists():
    pipeline = load_pipeline(PIPELINE)
    assert check_keys(pipeline) == []
    assert {n.service for n in pipeline.nodes} <= set(SERVICES)
    loop = {"annotations", "simdetector", "parser", "attention"}
    assert loop <= {n.service for n in pipeline.nodes}
    assert pipeline.source == "annotations"


def test_the_feedback_edge_is_written_out():
    pipeline = load_pipeline(PIPELINE)
    written = {key: n.id for n in pipeline.nodes for key in n.writes}
    assert written["stare/cam0/attention"] == "attention"
    assert written["stare/cam0/actions/*"] == "simdetector"
    assert written["stare/cam0/beliefs-done"] == "parser"
    assert "stare/cam0/beliefs-done" in pipeline.node("annotations").reads
    assert "stare/cam0/attention" in pipeline.node("simdetector").reads


def test_parameters_load_and_references_resolve(clip_dir):
    pipeline = apply_sets(load_pipeline(PIPELINE), [f"annotations.annotations={clip_dir}",
                                                    "annotations.step_frames=10"])
    check_parameters(pipeline)
    det = pipeline.node("simdetector").parameters
    assert det["annotations"] == str(clip_dir) and det["step_frames"] == 10
    grammars = Path(pipeline.node("parser").parameters["grammars"])
    assert grammars.is_absolute()
    assert grammars == ROOT / "pipelines" / "virat" / "grammars-durations"


def test_a_missing_producer_is_reported():
    pipeline = parse_pipeline({"nodes": [
        {"id": "a", "service": "attention", "reads": ["stare/c/tracks"],
         "writes": ["stare/c/attention"]}]})
    assert check_keys(pipeline) == ["node 'a' reads stare/c/tracks but no node writes it"]


def test_unknown_set_keys_name_the_node_and_parameter():
    pipeline = load_pipeline(PIPELINE)
    with pytest.raises(PipelineError, match="no node 'nosuch'"):
        apply_sets(pipeline, ["nosuch.budget=2"])
    with pytest.raises(PipelineError, match="node 'attention' .* no parameter 'bugdet'"):
        apply_sets(pipeline, ["attention.bugdet=2"])
    with pytest.raises(PipelineError, match="NODE.PARAM=VALUE"):
        apply_sets(pipeline, ["attention"])
    bad = apply_sets(pipeline, ["attention.policy=nope"])
    with pytest.raises(PipelineError, match="node 'attention'.*policy"):
        check_parameters(bad)


def test_malformed_files_are_errors():
    with pytest.raises(PipelineError, match="unknown service 'nope'"):
        parse_pipeline({"nodes": [{"id": "a", "service": "nope"}]})
    with pytest.raises(PipelineError, match="unique"):
        parse_pipeline({"nodes": [{"id": "a", "service": "parser"},
                                  {"id": "a", "service": "parser"}]})
    with pytest.raises(PipelineError, match="source"):
        parse_pipeline({"source": "b", "nodes": [{"id": "a", "service": "parser"}]})


def test_key_expressions_intersect():
    assert keys_intersect("stare/c/actions/*", "stare/c/actions/3")
    assert keys_intersect("stare/c/**", "stare/c/belief/1")
    assert keys_intersect("stare/**", "stare/c/tracks")
    assert not keys_intersect("stare/c/tracks", "stare/d/tracks")
    assert not keys_intersect("stare/c/belief/*", "stare/c/belief")


def test_parameters_become_flags():
    node = Node("p", "parser", {"prune": 0.5, "viterbi": False, "max_states": None,
                                "shard": "0/1", "connect": ["a", "b"], "step_timeout": 3})
    assert node_argv(node, "cam1") == [
        "--prune", "0.5", "--no-viterbi", "--shard", "0/1", "--connect", "a", "--connect",
        "b", "--step-timeout", "3", "--camera", "cam1"]
    assert node_argv(Node("p", "parser", {"lockstep": True})) == ["--lockstep"]


# --- the launcher -----------------------------------------------------------------------


def test_stare_run_plays_the_clip_and_exits_0(clip_dir):
    proc = subprocess.run(
        [sys.executable, "-m", "stare", "run", str(PIPELINE),
         "--set", f"annotations.annotations={clip_dir}"],
        cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert "annotations | " in out and "parser      | " in out
    assert "end of stream after 20 steps" in out
    assert "annotations finished: end of stream" in out
    assert "Traceback" not in out
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.loop.inputs import load_clips

    n_tracks = len(AnnotationSourceHandler(load_clips(clip_dir)[0], "cam0").spans)
    summary = [line for line in out.splitlines() if "summary:" in line]
    assert summary and f"summary: {n_tracks} track(s): " in summary[0], out


def test_the_run_summary_counts_activities_and_lists_tracks():
    from stare.schemas.messages import TrackEnded
    from stare.services.launcher.watch import summary_lines

    def ended(track, best, p, observed, reinitialised=False):
        other = "other" if best != "other" else "delivery"
        return TrackEnded(camera_id="cam0", step=9, track_id=track, t_ns=0,
                          grammars=[best, other], final_posterior=[p, 1 - p],
                          sentence_log_likelihood=[-1.0, -2.0], best=best,
                          viterbi_symbols={}, viterbi_log_probability=[None, None],
                          n_steps=10, n_observed=observed, reinitialised=reinitialised)

    lines = summary_lines([ended(3, "other", 0.6, 1), ended(1, "delivery", 0.9, 4, True),
                           ended(2, "delivery", 0.8, 2)], limit=2)
    assert lines == ["3 track(s): delivery 2, other 1; 7 of 30 track-steps observed",
                     "  cam0/1: delivery 0.90, observed 4 of 10 steps (re-initialised)",
                     "  cam0/2: delivery 0.80, observed 2 of 10 steps",
                     "  ... and 1 more"]
    assert summary_lines([]) == ["no track ended (no parser results reached the launcher)"]


def test_stare_run_bad_set_exits_2(capsys):
    from stare.cli.main import main

    assert main(["run", str(PIPELINE), "--set", "parser.nosuch=1"]) == 2
    err = capsys.readouterr().err
    assert "stare run: error:" in err and "'parser'" in err and "'nosuch'" in err


def test_stare_run_stops_everything_on_sigterm(clip_dir):
    proc = subprocess.Popen(
        [sys.executable, "-m", "stare", "run", str(PIPELINE),
         "--set", f"annotations.annotations={clip_dir}", "--set", "annotations.lockstep=false",
         "--set", "annotations.rate_hz=1"],
        cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        deadline = time.monotonic() + 30
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "playing SYNTH" in line or time.monotonic() > deadline:
                break
        assert any("playing SYNTH" in line for line in lines), "".join(lines)
        started = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=10)
        assert time.monotonic() - started < 6
        assert proc.returncode == 128 + signal.SIGTERM, "".join(lines) + rest
        assert "SIGTERM: stopping" in rest
    finally:
        stop_process(proc)
        if proc.stdout:
            proc.stdout.close()


def test_a_crashing_node_is_restarted_with_backoff_then_given_up():
    # /bin/false stands in for the Python of every node: each start exits 1 at once.
    pipeline = Pipeline((Node("a", "parser"), Node("b", "attention")), source="a")
    out = io.StringIO()
    started = time.monotonic()
    rc = Launcher(pipeline, connect="tcp/127.0.0.1:9", max_restarts=2, out=out,
                  python="/bin/false").run()
    text = out.getvalue()
    assert rc == 1, text
    assert "a exited with 1; restart in 0.5 s" in text
    assert "a exited with 1; restart in 1 s" in text
    assert "giving up" in text
    assert 1.4 < time.monotonic() - started < 5


def test_stare_service_offers_every_service_of_the_pipeline_files():
    from stare.cli.run import SERVICE_NAMES
    from stare.services.pipeline import SERVICES

    assert set(SERVICE_NAMES) == set(SERVICES)


def test_the_report_names_what_a_recorder_did_not_record():
    from stare.schemas.messages import ServiceStats
    from stare.services.launcher.watch import recording_losses

    def stats(instance, **extra):
        return ServiceStats(camera_id="cam0", service="recorder", instance=instance, t_ns=0,
                            uptime_s=1.0, extra={k: float(v) for k, v in extra.items()})

    assert recording_losses([stats("a", recorded=10)]) == []
    assert recording_losses([stats("b", unrecorded=7, queue_dropped=2), stats("a")]) == [
        "recorder b: 7 unrecorded, 2 queue dropped: the recording misses them"]
