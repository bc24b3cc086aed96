"""Record a lockstep run, replay its tracks with another policy, compare with a direct run.

Three runs of a tiny synthetic clip (3 people at once, 20 steps, 5 tracks), every service a
real process over a real router on loopback, each recorded to MCAP by the recorder:

* ``orig``: ``stare run`` of the loop with policy ``random`` and a recorder node;
* ``direct``: the same with policy ``mmia``;
* ``replay``: attention (``mmia``), simdetector and parser live, ``stare replay
  orig.mcap --lockstep`` as the source.

The replayed run must make exactly the direct run's decisions, step by step, with the
same beliefs, and no message may be lost on the way.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest
import zenoh_fixtures
from test_services import GRAMMARS, _start
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import ActivityBelief, AttentionDecision, StepTracks, TrackEnded
from stare.services.mcap_io.reader import iter_messages

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

CAMERA = "replay-test"
RECORDER = f"recorder-{CAMERA}"  # stare.services.annotations.instance_for("recorder", CAMERA)
PEERS = ("attention", "simdetector", "parser", "recorder")


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("replay-clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


PIPELINE = """\
camera: {camera}
source: annotations
nodes:
  - id: annotations
    service: annotations
    parameters: {{annotations: {clip}, lockstep: true, start_timeout: 30, step_timeout: 5,
                  wait_for: [attention, simdetector, parser, recorder]}}
  - id: attention
    service: attention
    parameters: {{policy: {policy}, budget: 1, seed: 0}}
  - id: simdetector
    service: simdetector
    parameters: {{annotations: {clip}, seed: 0}}
  - id: parser
    service: parser
    parameters: {{grammars: {grammars}}}
  - id: recorder
    service: recorder
    parameters: {{out: {out}, instance: {recorder}, flush_interval: 0.2}}
"""


def recorded_run(clip: Path, tmp: Path, policy: str, camera: str = CAMERA,
                 replay: Path | None = None) -> Path:
    """``stare run`` of the loop with ``policy`` and a recorder; the .mcap file. With
    ``replay``, ``stare run --replay`` of that recording in place of the annotations."""
    name = policy if replay is None else f"{policy}-replayed"
    out = tmp / f"rec-{name}"
    pipeline = tmp / f"{name}.yaml"
    pipeline.write_text(PIPELINE.format(camera=camera, clip=clip, policy=policy,
                                        grammars=GRAMMARS, out=out,
                                        recorder=f"recorder-{camera}"))
    extra = [] if replay is None else ["--replay", str(replay)]
    run = subprocess.run([sys.executable, "-m", "stare", "run", str(pipeline), *extra],
                         cwd=ROOT, env=child_env(), capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "end of stream" in run.stdout, run.stdout
    assert "report: nothing lost" in run.stdout, run.stdout
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) == 1, (files, run.stdout)
    return files[0]


def _replayed_run(router: str, zsession, recording: Path, clip: Path, tmp: Path,
                  policy: str):
    """The loop with ``policy`` live and ``stare replay --lockstep`` as the source;
    (.mcap of the run, replay's stdout)."""
    out = tmp / f"rec-replay-{policy}"
    ended: list[bytes] = []
    listener = zsession.declare_subscriber(keys.track_ended(CAMERA),
                                           lambda s: ended.append(s.payload.to_bytes()))
    procs = [
        _start("stare.services.parser", router, tmp / "parser.log", "--grammars", str(GRAMMARS),
               camera=CAMERA),
        _start("stare.services.attention", router, tmp / "attention.log", "--policy", policy,
               "--budget", "1", "--seed", "0", camera=CAMERA),
        _start("stare.services.simdetector", router, tmp / "det.log", "--annotations",
               str(clip), "--seed", "0", camera=CAMERA),
        _start("stare.services.recorder", router, tmp / "recorder.log", "--out", str(out),
               "--instance", RECORDER, "--flush-interval", "0.2", camera=CAMERA),
    ]
    try:
        replay = subprocess.run(
            [sys.executable, "-m", "stare", "replay", str(recording), "--lockstep",
             "--connect", router, "--camera", CAMERA, "--start-timeout", "30",
             "--step-timeout", "5", *(a for p in PEERS for a in ("--wait-for", p))],
            cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=120)
        # TrackEnded travels at a lower priority than BeliefsDone: let the last ones in
        wait_for(lambda: len(ended) >= 5, 10, "every TrackEnded")
        time.sleep(0.2)
    finally:
        listener.undeclare()
        statuses = [stop_process(p) for p in procs]
    logs = {p.name: p.read_text() for p in tmp.glob("*.log")}
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert statuses == [0, 0, 0, 0], logs
    for name, text in logs.items():
        assert "Traceback" not in text, (name, text)
    files = sorted(out.glob("stare-*.mcap"))
    assert len(files) == 1, files
    return files[0], replay.stdout


def _messages(path: Path) -> dict[type, list]:
    out: dict[type, list] = defaultdict(list)
    for topic, m in iter_messages(path):
        if keys.parse(topic).kind in (keys.Kind.STATS, keys.Kind.HEARTBEAT):
            continue
        msg = codec.decode_for_key(topic, m.data)
        out[type(msg)].append(msg)
    return out


@pytest.fixture(scope="module")
def runs(router, zsession, clip_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay-runs")
    orig = recorded_run(clip_dir, tmp, "random")
    direct = recorded_run(clip_dir, tmp, "mmia")
    (tmp / "replay").mkdir()
    replayed, stdout = _replayed_run(router, zsession, orig, clip_dir, tmp / "replay", "mmia")
    node = recorded_run(clip_dir, tmp, "mmia", replay=orig)
    return {"orig": _messages(orig), "direct": _messages(direct),
            "replay": _messages(replayed), "stdout": stdout, "node": _messages(node),
            "files": {"orig": orig, "direct": direct, "replay": replayed}, "clip": clip_dir}


def _decisions(msgs) -> dict[int, list[int]]:
    decisions = msgs[AttentionDecision]
    by_step = {d.step: d for d in decisions}
    assert len(by_step) == len(decisions), "one decision per step"
    return {s: list(by_step[s].chosen_track_ids) for s in sorted(by_step)}


def test_the_replayed_run_decides_as_the_direct_run(runs):
    direct, replay, orig = (_decisions(runs[k]) for k in ("direct", "replay", "orig"))
    assert sorted(direct) == list(range(20))
    assert replay == direct
    assert {d.policy for d in runs["replay"][AttentionDecision]} == {"mmia"}
    assert orig != direct  # the recorded run's policy decided otherwise


def test_a_replay_node_in_the_pipeline_decides_as_the_direct_run(runs):
    """``stare run PIPELINE --replay orig.mcap``: the same loop, the recording as source."""
    assert _decisions(runs["node"]) == _decisions(runs["direct"])
    assert runs["node"][StepTracks] == runs["orig"][StepTracks]
    beliefs = {(b.step, b.track_id): b.posterior for b in runs["node"][ActivityBelief]}
    direct = {(b.step, b.track_id): b.posterior for b in runs["direct"][ActivityBelief]}
    assert beliefs.keys() == direct.keys()
    assert all(beliefs[k] == pytest.approx(direct[k], abs=1e-12) for k in direct)


def test_the_replayed_run_has_the_direct_run_beliefs(runs):
    def beliefs(msgs):
        return {(b.step, b.track_id): (b.posterior, b.observed)
                for b in msgs[ActivityBelief]}

    direct, replay = beliefs(runs["direct"]), beliefs(runs["replay"])
    assert sorted(replay) == sorted(direct)
    for k, (posterior, observed) in direct.items():
        assert replay[k][1] == observed
        assert replay[k][0] == pytest.approx(posterior, abs=1e-12)
    ended = {e.track_id: e.final_posterior for e in runs["replay"][TrackEnded]}
    assert ended.keys() == {e.track_id for e in runs["direct"][TrackEnded]}
    assert len(ended) == 5


def test_no_message_was_lost(runs):
    orig_tracks = runs["orig"][StepTracks]
    assert [t.step for t in orig_tracks] == list(range(20))
    # every recorded tracks message went out, once, in order, unchanged
    assert runs["replay"][StepTracks] == orig_tracks
    line = re.search(r"replay: sent (\d+) messages \(tracks (\d+);.*dropped (\d+) .*"
                     r"step timeouts (\d+)", runs["stdout"])
    assert line, runs["stdout"]
    sent, tracks, dropped, timeouts = map(int, line.groups())
    assert (sent, tracks, dropped, timeouts) == (20, 20, 0, 0)
    # and the live loop answered every step
    assert len(runs["replay"][AttentionDecision]) == 20


# --- stare eval --recording ------------------------------------------------------------


def test_eval_on_a_recording_gives_the_clip_report(runs, tmp_path):
    import json

    from stare.cli.main import main
    from stare.evaluation.annotations import evaluate

    out = tmp_path / "eval"
    argv = ["eval", "--recording", str(runs["files"]["orig"]), "--annotations",
            str(runs["clip"]), "--grammars", str(GRAMMARS), "--policies", "mmia,random",
            "--seeds", "2", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    recording = report.pop("recording")
    assert recording["n_steps"] == 20 and recording["complete"] and not recording["damaged"]
    assert recording["topic"] == keys.tracks(CAMERA)
    direct = evaluate(str(runs["clip"]), GRAMMARS, ["mmia", "random"], seeds=2,
                      progress=False)
    assert report == json.loads(json.dumps(direct))


def test_eval_on_a_recording_of_other_annotations_is_refused(runs, tmp_path, capsys):
    from stare.cli.main import main
    from stare.synth.annotations import make_annotation_set

    other = tmp_path / "other"
    make_annotation_set(other, 1, people_at_once=2, seconds=10.0, seed=5)
    argv = ["eval", "--recording", str(runs["files"]["orig"]), "--annotations", str(other),
            "--grammars", str(GRAMMARS), "--policies", "mmia", "--seeds", "1",
            "--out", str(tmp_path / "eval"), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "step 0 has tracks" in err and "must be of these annotations" in err, err
    assert main([*argv[:2], str(tmp_path / "missing.mcap"), *argv[3:]]) == 2
    assert "no such recording" in capsys.readouterr().err
