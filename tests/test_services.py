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
import time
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


# --- the parser's "step finished" rule, without Zenoh -----------------------------------


class _FakeService:
    def __init__(self) -> None:
        self.published: list = []
        self.counts: dict[str, float] = {}

    def publish(self, key, msg) -> None:
        self.published.append((key, msg))

    def count(self, name, n=1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n

    def refuse(self, key, msg, reason, why="") -> None:
        self.refused = [*getattr(self, "refused", []), (key, msg.step, reason)]

    def progress(self, step) -> None:
        pass


def _shell(step_timeout: float = 10.0):
    from stare.services.parser import ParserConfig, ParserShell

    svc = _FakeService()
    config = ParserConfig(grammars=str(GRAMMARS), camera="c", step_timeout=step_timeout)
    return svc, ParserShell(svc, config)  # type: ignore[arg-type]


def test_parser_group_prune_setting_reaches_the_beliefs():
    from stare.services.parser import ParserConfig, ParserShell

    config = ParserConfig(grammars=str(GRAMMARS), camera="c", group_prune=1e-4)
    shell = ParserShell(_FakeService(), config)  # type: ignore[arg-type]
    assert shell.handler._options["group_prune"] == 1e-4


def test_parser_merge_origins_setting_reaches_the_beliefs():
    from stare.services.parser import ParserConfig, ParserShell

    default = ParserShell(_FakeService(), ParserConfig(grammars=str(GRAMMARS), camera="c"))
    assert default.handler._options["merge_origins"] is False
    config = ParserConfig(grammars=str(GRAMMARS), camera="c", merge_origins=True)
    shell = ParserShell(_FakeService(), config)  # type: ignore[arg-type]
    assert shell.handler._options["merge_origins"] is True


def _tracks(step: int, ids, final: bool = False, start: bool = False, origin=None):
    from stare.schemas.messages import StepTracks, TrackBox

    return StepTracks(camera_id="c", step=step, t_ns=0, frame_start=0, frame_end=1,
                      tracks=[TrackBox(track_id=i, bbox_xywh_px=(0.0, 0.0, 1.0, 1.0))
                              for i in ids], final=final, start=start, origin=origin)


def _decision(step: int, chosen):
    return AttentionDecision(camera_id="c", step=step, t_ns=0, policy="mmia", budget=1,
                             chosen_track_ids=list(chosen))


def _actions(step: int, track: int):
    from stare.schemas.messages import ActionLikelihoods
    from stare.virat import TERMINALS

    return ActionLikelihoods(camera_id="c", step=step, track_id=track, t_ns=0,
                             terminals=list(TERMINALS), likelihoods=[0.5] * len(TERMINALS),
                             observed=True, source="sim")


def _done_steps(svc) -> list[int]:
    return [m.step for _, m in svc.published if isinstance(m, BeliefsDone)]


def test_parser_finishes_a_step_once_the_chosen_tracks_are_answered():
    svc, shell = _shell()
    shell.on_decision(_decision(0, [1]))  # the decision may come before the tracks
    shell.on_tracks(_tracks(0, [1, 2]))
    assert _done_steps(svc) == []
    shell.on_actions(_actions(0, 1))
    assert _done_steps(svc) == [0]
    beliefs = [m for _, m in svc.published if isinstance(m, ActivityBelief)]
    assert [(b.track_id, b.observed) for b in beliefs] == [(1, True), (2, False)]
    shell.on_tracks(_tracks(1, [1, 2], final=True))
    shell.on_decision(_decision(1, []))  # nothing chosen: finished at once
    assert _done_steps(svc) == [0, 1]
    assert sorted(m.track_id for _, m in svc.published if isinstance(m, TrackEnded)) == [1, 2]


def test_parser_finishes_earlier_steps_first_and_times_out():
    svc, shell = _shell(step_timeout=0.01)
    shell.on_tracks(_tracks(0, [1]))
    shell.on_tracks(_tracks(1, [1]))
    shell.on_decision(_decision(1, []))  # step 1 is ready: step 0 is finished before it
    assert _done_steps(svc) == [0, 1]
    shell.on_tracks(_tracks(2, [1]))
    shell.on_decision(_decision(2, [1]))  # the detector never answers
    time.sleep(0.02)
    shell.try_finish()
    assert _done_steps(svc) == [0, 1, 2]
    assert svc.counts == {"step_timeouts": 1}


def test_a_far_future_step_is_refused_and_the_stream_goes_on():
    svc, shell = _shell()
    shell.on_tracks(_tracks(0, [1]))
    shell.on_decision(_decision(0, []))
    shell.on_tracks(_tracks(100_000, [1]))  # forged: adopting it would make step 1 late
    assert svc.counts.get("future_tracks") == 1
    shell.on_tracks(_tracks(1, [1]))
    shell.on_decision(_decision(1, []))
    assert _done_steps(svc) == [0, 1] and "late_tracks" not in svc.counts


def test_the_step_clock_refuses_only_what_is_far_ahead():
    from stare.loop.base import StepClock

    clock = StepClock(max_ahead=3)
    assert [clock.check(s) for s in (10, 13, 17, 12, 16)] == ["ok", "ok", "future", "ok", "ok"]
    assert clock.newest == 16
    clock.restart()
    assert clock.check(0) == "ok" and clock.newest == 0
    with pytest.raises(ValueError, match="max_ahead"):
        StepClock(max_ahead=0)


def test_a_stray_step_0_or_a_foreign_source_does_not_wipe_the_beliefs():
    from stare.schemas.messages import Origin

    source = Origin("annotations/a", 1, 0)
    svc, shell = _shell()
    for step in range(70):
        shell.on_tracks(_tracks(step, [1], start=step == 0, origin=source))
        shell.on_decision(_decision(step, []))
    handler = shell.handler
    shell.on_tracks(_tracks(0, [1]))  # forged: no origin, no start flag
    shell.on_tracks(_tracks(0, [1], origin=source))  # the same source, far behind
    shell.on_tracks(_tracks(70, [1], origin=Origin("forger/x", 1, 0)))
    assert shell.handler is handler  # no fresh beliefs
    assert svc.refused == [("stare/c/tracks", 0, "foreign"), ("stare/c/tracks", 0, "behind"),
                           ("stare/c/tracks", 70, "foreign")]
    assert svc.counts == {"foreign_tracks": 2, "behind_tracks": 1}
    restarted = Origin("annotations/a", 2, 0)  # a new epoch says start: a new stream
    shell.on_tracks(_tracks(0, [1], start=True, origin=restarted))
    assert shell.handler is not handler and shell.finished is None


def test_the_step_clock_verdicts():
    from stare.loop.base import StepClock

    clock = StepClock(max_ahead=3)
    a, b = ("a", 1), ("b", 1)
    verdicts = [clock.take(0, source=a), clock.take(1, source=a), clock.take(9, source=a),
                clock.take(2, source=b), clock.take(4, source=a), clock.take(0, source=a),
                clock.take(6, source=a, final=True), clock.take(0, source=a),
                clock.take(3, source=b, start=True), clock.take(4, source=b)]
    # the step 0 after the final step has no ``start``: not a restart (a step number
    # never says one), but a step far behind
    assert verdicts == ["ok", "ok", "future", "foreign", "ok", "behind", "ok", "behind",
                        "new", "ok"]


def test_a_parser_back_from_a_long_stall_takes_the_stream_again_and_resynchronises():
    """100 steps lost (more than the clock's 64): the source's sequence numbers show that
    it really sent them, so the next step is taken (not refused as "future"), and the
    track the parser knew is stepped over the lost steps and marked."""
    from stare.schemas.messages import Origin, TrackEnded

    svc, shell = _shell()
    for step in (0, 1, 102, 103):
        shell.on_tracks(_tracks(step, [1], final=step == 103,
                                origin=Origin("annotations/a", 1, step)))
        shell.on_decision(_decision(step, []))
    assert _done_steps(svc) == [0, 1, 102, 103] and not getattr(svc, "refused", [])
    (ended,) = [m for _, m in svc.published if isinstance(m, TrackEnded)]
    assert ended.reinitialised and ended.n_steps == 104
    assert svc.counts == {"skipped_steps": 100}
    # a far step whose number did not move as far is still refused
    svc, shell = _shell()
    for step, seq in ((0, 0), (1, 1), (500, 2)):
        shell.on_tracks(_tracks(step, [1], origin=Origin("annotations/a", 1, seq)))
    assert svc.refused == [("stare/c/tracks", 500, "future")]


def test_the_attention_refuses_a_far_future_step_too():
    from stare.services.attention import AttentionConfig, AttentionShell

    svc = _FakeService()
    shell = AttentionShell(svc, AttentionConfig(camera="c", policy="round-robin",
                                                belief_wait=0.0))
    shell.on_tracks(_tracks(0, [1]))
    shell.on_tracks(_tracks(100_000, [1]))
    shell.on_tracks(_tracks(1, [1]))
    assert svc.counts.get("future_tracks") == 1
    assert [m.step for _, m in svc.published if isinstance(m, AttentionDecision)] == [0, 1]
