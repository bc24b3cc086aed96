"""The four attention-loop services as real processes against a real router on loopback.

A tiny synthetic clip (3 people at once, 20 steps, 5 tracks) is played in lockstep with
policy mmia and budget 1; a client session of the test process listens to the decisions,
beliefs and ended tracks, and the final posteriors are compared with the in-process
evaluator's (`stare.evaluation.annotations.run_clip`) for the same seed.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh_fixtures
from zenoh_fixtures import ROOT, child_env, stop_process, wait_for

from stare.schemas import codec, keys
from stare.schemas.messages import ActivityBelief, AttentionDecision, BeliefsDone, TrackEnded

router = zenoh_fixtures.router
zsession = zenoh_fixtures.zsession

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
CAMERA = "svc-test"


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


def _start(module: str, router: str, log: Path, *flags: str,
           camera: str = CAMERA) -> subprocess.Popen:
    with log.open("w") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [sys.executable, "-m", module, "--connect", router, "--camera", camera, *flags],
            cwd=ROOT, env=child_env(), stdout=out, stderr=subprocess.STDOUT)


class Listener:
    def __init__(self, session, camera: str = CAMERA) -> None:
        self.lock = threading.Lock()
        self.got: dict[type, list] = {t: [] for t in (ActivityBelief, AttentionDecision,
                                                      BeliefsDone, TrackEnded)}
        self.subs = [
            session.declare_subscriber(keys.belief_all(camera), self._cb(ActivityBelief)),
            session.declare_subscriber(keys.attention(camera), self._cb(AttentionDecision)),
            session.declare_subscriber(keys.beliefs_done(camera), self._cb(BeliefsDone)),
            session.declare_subscriber(keys.track_ended(camera), self._cb(TrackEnded)),
        ]

    def _cb(self, type_):
        def on_sample(sample) -> None:
            msg = codec.decode(sample.payload, type_)
            with self.lock:
                self.got[type_].append(msg)
        return on_sample

    def __getitem__(self, type_) -> list:
        with self.lock:
            return list(self.got[type_])

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def _run_loop(router, zsession, clip_dir: Path, logs: Path, camera: str, shards: int = 1):
    """Play the clip through the four services (``shards`` parser processes); a generator
    yielding (listener, source handler, source exit status) once every track ended."""
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.services.annotations import load_source_clip

    listener = Listener(zsession, camera)
    procs = []
    try:
        for i in range(shards):
            procs.append(_start("stare.services.parser", router, logs / f"parser{i}.log",
                                "--grammars", str(GRAMMARS), "--shard", f"{i}/{shards}",
                                camera=camera))
        procs.append(_start("stare.services.attention", router, logs / "attention.log",
                            "--policy", "mmia", "--budget", "1", "--seed", "0", camera=camera))
        procs.append(_start("stare.services.simdetector", router, logs / "det.log",
                            "--annotations", str(clip_dir), "--seed", "0", camera=camera))
        source = _start("stare.services.annotations", router, logs / "annotations.log",
                        "--annotations", str(clip_dir), "--lockstep", "--parser-shards",
                        str(shards), "--start-timeout", "20", "--step-timeout", "5",
                        camera=camera)
        try:
            rc = source.wait(45)
        except subprocess.TimeoutExpired:
            stop_process(source)
            pytest.fail("the annotation source did not finish within 45 s:\n"
                        + (logs / "annotations.log").read_text())
        handler = AnnotationSourceHandler(load_source_clip(str(clip_dir)), camera)
        wait_for(lambda: len(listener[TrackEnded]) >= len(handler.spans), 10,
                 "a TrackEnded of every track")
        yield listener, handler, rc
    finally:
        for proc in procs:
            stop_process(proc)
        listener.close()


@pytest.fixture(scope="module")
def loop_run(router, zsession, clip_dir, tmp_path_factory):
    """Run the loop once; yields (listener, source handler, logs dir, {"annotations": rc})."""
    logs = tmp_path_factory.mktemp("logs")
    for listener, handler, rc in _run_loop(router, zsession, clip_dir, logs, CAMERA):
        yield listener, handler, logs, {"annotations": rc}


def _in_process_results(clip_dir: Path, observation: str = "soft", grammars: Path = GRAMMARS):
    from stare.evaluation.annotations import run_clip
    from stare.loop.inputs import load_clips, load_grammars
    from stare.loop.simdetector import detector_confusion

    compiled = load_grammars(grammars)
    results, _ = run_clip(load_clips(clip_dir)[0], 0, compiled, "mmia", 0, budget=1,
                          confusion=detector_confusion(compiled[0].alphabet, 0.2),
                          observation=observation)
    return results


def _assert_same_posteriors(ended_messages, results) -> None:
    ended = {e.track_id: e for e in ended_messages}
    assert sorted(ended) == [r.track_id for r in results]
    for r in results:
        e = ended[r.track_id]
        assert e.n_observed == r.n_observed
        assert e.best == r.best
        got = dict(zip(e.grammars, e.final_posterior, strict=True))
        assert got == pytest.approx(r.final_posterior, abs=1e-9)


def test_source_ends_the_stream_with_status_0(loop_run):
    _, handler, logs, statuses = loop_run
    assert statuses["annotations"] == 0, (logs / "annotations.log").read_text()
    assert "end of stream after 20 steps" in (logs / "annotations.log").read_text()
    assert handler.n_steps == 20 and len(handler.spans) == 5


def test_one_decision_per_step_within_budget(loop_run):
    listener, handler, _, _ = loop_run
    decisions = listener[AttentionDecision]
    assert sorted(d.step for d in decisions) == list(range(handler.n_steps))
    for d in decisions:
        assert len(d.chosen_track_ids) <= 1
        assert set(d.chosen_track_ids) <= set(handler.live_at(d.step))


def test_one_belief_per_live_track_and_step(loop_run):
    listener, handler, _, _ = loop_run
    beliefs = listener[ActivityBelief]
    pairs = sorted((b.step, b.track_id) for b in beliefs)
    expected = sorted((s, i) for s in range(handler.n_steps) for i in handler.live_at(s))
    assert pairs == expected
    done = listener[BeliefsDone]
    assert sorted(d.step for d in done) == list(range(handler.n_steps))


def test_every_track_ends_once(loop_run):
    listener, handler, _, _ = loop_run
    ended = listener[TrackEnded]
    assert sorted(e.track_id for e in ended) == sorted(handler.spans)
    for e in ended:
        span = handler.spans[e.track_id]
        assert e.step == span.last_step and e.n_steps == span.n_steps
        assert not e.reinitialised


def test_same_posteriors_as_the_in_process_evaluator(loop_run, clip_dir):
    listener, _, _, _ = loop_run
    _assert_same_posteriors(listener[TrackEnded], _in_process_results(clip_dir))


def test_no_errors_in_the_service_logs(loop_run):
    _, _, logs, _ = loop_run
    for name in ("parser0", "attention", "det"):
        text = (logs / f"{name}.log").read_text()
        assert "Traceback" not in text, text
        assert "handler of" not in text, text  # no handler errors


def test_bad_settings_exit_2(capsys):
    from stare.cli.main import main

    assert main(["service", "parser", "--grammars", str(GRAMMARS), "--shard", "2/2"]) == 2
    assert "I must be below N" in capsys.readouterr().err
    assert main(["service", "attention", "--policy", "nope"]) == 2
    assert main(["service", "annotations"]) == 2
    assert "--annotations is required" in capsys.readouterr().err


def test_two_parser_shards_give_the_same_numbers(router, zsession, clip_dir, tmp_path):
    camera = "svc-shards"
    for listener, handler, rc in _run_loop(router, zsession, clip_dir, tmp_path, camera, 2):
        assert rc == 0, (tmp_path / "annotations.log").read_text()
        done = listener[BeliefsDone]
        assert sorted((d.step, d.shard) for d in done) == [
            (s, k) for s in range(handler.n_steps) for k in range(2)]
        for d in done:
            assert all(i % 2 == d.shard for i in d.track_ids)
        _assert_same_posteriors(listener[TrackEnded], _in_process_results(clip_dir))


def test_the_source_times_out_on_a_dead_parser_and_carries_on(router, clip_dir, tmp_path):
    log = tmp_path / "annotations.log"
    source = _start("stare.services.annotations", router, log, "--annotations", str(clip_dir),
                    "--wait-for", "", "--step-timeout", "0.05", camera="svc-dead")
    try:
        assert source.wait(30) == 0, log.read_text()
    finally:
        stop_process(source)
    text = log.read_text()
    assert "no BeliefsDone(0) from 1 of 1 parser shard(s) within 0.05 s" in text
    assert "end of stream after 20 steps" in text
