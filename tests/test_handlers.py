"""Service handlers: the loop's message contract, run in one process without Zenoh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.belief import ActivityBelief as Belief
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import load_grammar
from stare.loop.handlers import (
    AnnotationSourceHandler,
    AttentionHandler,
    HandlerError,
    ParserHandler,
    SimDetectorHandler,
    camera_id_for,
    shard_of,
)
from stare.loop.simdetector import SimulatedDetector
from stare.schemas import codec
from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    StepTracks,
    TrackEnded,
)
from stare.virat import (
    TERMINALS,
    Clip,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
)

GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars"
SF = 2  # frames per step in the toy clip
CAM = "cam0"


def _zero():
    return 0


@pytest.fixture(scope="module")
def compiled():
    return tuple(CompiledGrammar(load_grammar(GRAMMARS / f"{n}.scfg"), TERMINALS)
                 for n in ("collection", "delivery", "other"))


@pytest.fixture(scope="module")
def clip():
    """Steps of 2 frames, 6 steps. Person 1: steps 0-5 with no box in step 2, unloads in
    steps 3-4. Person 2: steps 0-2, gets out in step 0. Person 3: steps 3-5. Car 0."""
    objects = [ObjectRecord(0, 12, f, (500, 500, 200, 100), ObjectType.CAR) for f in range(12)]
    objects += [ObjectRecord(1, 10, f, (10 + f, 20, 30, 60), ObjectType.PERSON)
                for f in range(12) if f not in (4, 5)]
    objects += [ObjectRecord(2, 6, f, (100, 20, 30, 60), ObjectType.PERSON) for f in range(6)]
    objects += [ObjectRecord(3, 6, f, (300, 20, 30, 60), ObjectType.PERSON)
                for f in range(6, 12)]
    mapping = [MappingRecord(0, EventType.UNLOADING, 3, 6, 8, (0, 1)),
               MappingRecord(1, EventType.GET_OUT_OF_VEHICLE, 2, 0, 1, (0, 2))]
    return Clip.from_records(objects, (), mapping, name="toy clip")


@pytest.fixture
def source(clip):
    return AnnotationSourceHandler(clip, CAM, SF, clock=_zero)


def test_source_steps_tracks_gaps_and_endings(source):
    msgs = list(source.steps())
    assert [m.step for m in msgs] == list(range(6))
    assert [[t.track_id for t in m.tracks] for m in msgs] == [
        [1, 2], [1, 2], [1, 2], [1, 3], [1, 3], [1, 3]]
    assert [m.ended_track_ids for m in msgs] == [[], [], [], [2], [], []]
    assert [m.final for m in msgs] == [False] * 5 + [True]
    assert (msgs[3].frame_start, msgs[3].frame_end) == (6, 8)
    # In the gap (step 2, no box for person 1) the last box seen is held.
    assert msgs[2].tracks[0].bbox_xywh_px == msgs[1].tracks[0].bbox_xywh_px == (13, 20, 30, 60)
    assert source.activities == {1: "delivery", 2: "other", 3: "other"}
    assert source.truth_symbol(1, 3) == source.truth_symbol(1, 4) == "unload"
    assert source.truth_symbol(1, 5) == "wander"
    assert source.truth_symbol(2, 0) == "getout"
    assert source.spans[2].n_steps == 3
    assert source.people_at_once() == 2
    for m in msgs:
        assert codec.decode(codec.encode(m), StepTracks) == m


def _decision(step, chosen, budget=None):
    return AttentionDecision(camera_id=CAM, step=step, t_ns=0, policy="mmia",
                             budget=len(chosen) if budget is None else budget,
                             chosen_track_ids=list(chosen))


def test_detector_answers_only_the_chosen(source):
    sim = SimulatedDetector(TERMINALS, seed=4)
    det = SimDetectorHandler(sim, source.truth_symbol, CAM, clock=_zero)
    tracks = source.step_message(3)
    out = det.on_decision(_decision(3, [3, 1]), tracks)
    assert [m.track_id for m in out] == [3, 1]
    assert out[1].likelihoods == sim.observe_for(1, 3, "unload").tolist()
    assert out[1].terminals == list(TERMINALS) and out[1].observed
    assert det.calls == 2
    assert det.on_decision(_decision(3, []), tracks) == []
    with pytest.raises(HandlerError, match="chose track 2, which is not in that step"):
        det.on_decision(_decision(3, [2]), tracks)
    with pytest.raises(HandlerError, match="paired with the tracks of step 2"):
        det.on_decision(_decision(3, [1]), source.step_message(2))
    for m in out:
        assert codec.decode(codec.encode(m), ActionLikelihoods) == m


def _run(source, compiled, parser, policy="all", budget=1, seed=0):
    """The lockstep loop; returns every message the parser and attention published."""
    sim = SimulatedDetector(TERMINALS, seed=seed)
    det = SimDetectorHandler(sim, source.truth_symbol, CAM, clock=_zero)
    att = AttentionHandler(policy, budget, 0.0, seed, CAM, clock=_zero)
    published = []
    for tracks in source.steps():
        parser.on_tracks(tracks)
        att.on_tracks(tracks)
        decision = att.decide(tracks.step)
        published.append(decision)
        for msg in det.on_decision(decision, tracks):
            parser.on_actions(msg)
        for msg in parser.finish_step(tracks.step):
            published.append(msg)
            if isinstance(msg, ActivityBelief):
                att.on_belief(msg)
    return published


def test_loop_matches_direct_beliefs(source, compiled):
    parser = ParserHandler(compiled, TERMINALS, CAM, clock=_zero)
    published = _run(source, compiled, parser, policy="mmia", budget=1)
    decisions = {m.step: m for m in published if isinstance(m, AttentionDecision)}
    beliefs = [m for m in published if isinstance(m, ActivityBelief)]
    # Recompute each track's beliefs directly: observed where chosen, missing elsewhere.
    sim = SimulatedDetector(TERMINALS, seed=0)
    for track_id, span in source.spans.items():
        direct = Belief(compiled, TERMINALS)
        mine = [b for b in beliefs if b.track_id == track_id]
        assert [b.step for b in mine] == list(range(span.first_step, span.last_step + 1))
        for b in mine:
            chosen = track_id in decisions[b.step].chosen_track_ids
            lik = (sim.observe_for(track_id, b.step, source.truth_symbol(track_id, b.step))
                   if chosen else None)
            state = direct.step(lik)
            assert b.observed == chosen
            assert b.posterior == pytest.approx(state.posterior.tolist(), abs=1e-12)
            assert b.mutual_information_bits == pytest.approx(state.mutual_information_bits)
            assert not b.reinitialised
    # New tracks (no belief yet) are observed first, in id order within the budget. Track 2
    # has a belief after step 0 (from a missing observation), so from step 1 on MI decides.
    assert decisions[0].chosen_track_ids == [1] and decisions[0].reason == "new-track"
    assert decisions[1].reason == "max-mi"
    assert decisions[3].chosen_track_ids == [3] and decisions[3].reason == "new-track"
    for m in published:
        assert codec.decode(codec.encode(m), type(m)) == m


def test_track_ended_and_beliefs_done(source, compiled):
    parser = ParserHandler(compiled, TERMINALS, CAM, viterbi=True, clock=_zero)
    published = _run(source, compiled, parser, policy="all")
    ended = {m.track_id: m for m in published if isinstance(m, TrackEnded)}
    assert sorted(ended) == [1, 2, 3]
    assert (ended[2].step, ended[2].n_steps, ended[2].n_observed) == (2, 3, 3)
    assert (ended[1].step, ended[1].n_steps) == (5, 6)
    assert ended[3].step == 5
    assert ended[1].best == ended[1].grammars[int(np.argmax(ended[1].final_posterior))]
    assert len(ended[1].viterbi_symbols["delivery"]) == 6
    assert sum(ended[1].final_posterior) == pytest.approx(1.0)
    # TrackEnded of track 2 is published while finishing step 3, after that step's beliefs.
    done = [m for m in published if isinstance(m, BeliefsDone)]
    assert [d.step for d in done] == list(range(6))
    assert done[3].track_ids == [1, 3]
    i = published.index(ended[2])
    assert isinstance(published[i - 1], ActivityBelief) and published[i - 1].step == 3
    assert isinstance(published[i + 1], BeliefsDone) and published[i + 1].step == 3


def test_without_viterbi_track_ended_has_no_parse(source, compiled):
    parser = ParserHandler(compiled, TERMINALS, CAM, viterbi=False, clock=_zero)
    ended = [m for m in _run(source, compiled, parser) if isinstance(m, TrackEnded)]
    assert all(m.viterbi_symbols == {} for m in ended)
    assert all(v is None for m in ended for v in m.viterbi_log_probability)


def test_shards_split_tracks_by_id_modulo(source, compiled):
    assert [shard_of(i, 2) for i in range(4)] == [0, 1, 0, 1]
    shards = [ParserHandler(compiled, TERMINALS, CAM, shard=k, n_shards=2, clock=_zero)
              for k in range(2)]
    owned = {0: set(), 1: set()}
    for tracks in source.steps():
        for k, p in enumerate(shards):
            p.on_tracks(tracks)
            for m in p.finish_step(tracks.step):
                if isinstance(m, ActivityBelief):
                    owned[k].add(m.track_id)
                if isinstance(m, BeliefsDone):
                    assert (m.shard, m.n_shards) == (k, 2)
    assert owned == {0: {2}, 1: {1, 3}}
    with pytest.raises(ValueError, match="shard must be an integer in"):
        ParserHandler(compiled, TERMINALS, CAM, shard=2, n_shards=2)


def test_restarted_parser_marks_tracks_reinitialised(source, compiled):
    parser = ParserHandler(compiled, TERMINALS, CAM, clock=_zero)
    msgs = list(source.steps())
    out = []
    for tracks in msgs[2:]:  # the parser comes up at step 2
        parser.on_tracks(tracks)
        out += parser.finish_step(tracks.step)
    beliefs = [m for m in out if isinstance(m, ActivityBelief)]
    flags = {(m.track_id, m.step): m.reinitialised for m in beliefs}
    assert flags[(1, 2)] and flags[(2, 2)] and flags[(1, 5)]  # it missed their start
    assert not flags[(3, 3)]  # it saw step 2 without track 3: a new track
    ended = {m.track_id: m for m in out if isinstance(m, TrackEnded)}
    assert ended[1].reinitialised and not ended[3].reinitialised


def test_a_gap_in_the_tracks_resynchronises_and_marks_the_known_tracks(source, compiled):
    """Steps 2 and 3 never reach the parser (the end of track 2 was in step 3's message):
    the tracks it knew are marked, stepped over the lost steps (no observations here, so
    track 1 ends exactly as in a clean run) and track 2 is ended."""
    msgs = list(source.steps())

    def play(steps):
        parser, out = ParserHandler(compiled, TERMINALS, CAM, clock=_zero), []
        for tracks in steps:
            parser.on_tracks(tracks)
            out += parser.finish_step(tracks.step)
        return parser, {m.track_id: m for m in out if isinstance(m, TrackEnded)}, out

    _, clean, _ = play(msgs)
    parser, ended, out = play(msgs[:2] + msgs[4:])
    assert parser.stats()["skipped_steps"] == 2
    assert sorted(ended) == [1, 2, 3] and all(m.reinitialised for m in ended.values())
    assert (ended[2].step, ended[2].n_steps) == (1, 2)  # the last step it was seen in
    assert ended[1].n_steps == clean[1].n_steps == 6
    assert ended[1].final_posterior == pytest.approx(clean[1].final_posterior, abs=1e-12)
    flags = {(m.track_id, m.step): m.reinitialised for m in out if isinstance(m, ActivityBelief)}
    assert not flags[(1, 1)] and flags[(1, 4)] and flags[(3, 4)]
    # a gap longer than MAX_RESYNC_STEPS: fresh beliefs instead of stepping that far
    import msgspec

    import stare.loop.parser as parser_module

    long_gap = [msgs[0], msgs[1]] + [
        msgspec.structs.replace(m, step=m.step + parser_module.MAX_RESYNC_STEPS)
        for m in msgs[4:]]
    _, far, _ = play(long_gap)
    assert far[1].reinitialised and far[1].n_steps == 2  # a fresh belief at the gap's end


def test_parser_observation_handling(source, compiled):
    parser = ParserHandler(compiled, TERMINALS, CAM, n_shards=2, shard=1, clock=_zero)
    tracks = source.step_message(0)
    parser.on_tracks(tracks)
    lik = np.linspace(0.1, 0.9, len(TERMINALS))

    def obs(track_id, values, terminals=TERMINALS, observed=True, step=0):
        return ActionLikelihoods(camera_id=CAM, step=step, track_id=track_id, t_ns=0,
                                 terminals=list(terminals), likelihoods=list(values),
                                 observed=observed, source="test")

    # Terminals in another order are put back in the parser's order.
    parser.on_actions(obs(1, lik[::-1], TERMINALS[::-1]))
    parser.on_actions(obs(1, np.ones(len(TERMINALS))))  # a second one: dropped
    parser.on_actions(obs(2, lik))  # shard 0's track: dropped
    out = parser.finish_step(0)
    direct = Belief(compiled, TERMINALS).step(lik)
    (belief,) = [m for m in out if isinstance(m, ActivityBelief)]
    assert belief.track_id == 1 and belief.observed
    assert belief.posterior == pytest.approx(direct.posterior.tolist())
    assert parser.stats()["dropped"] == 2
    parser.on_actions(obs(1, lik, step=0))  # late: dropped
    assert parser.stats()["dropped"] == 3
    parser.on_tracks(source.step_message(1))
    parser.on_actions(obs(1, lik, observed=False, step=1))  # "not looked at": missing
    (belief,) = [m for m in parser.finish_step(1) if isinstance(m, ActivityBelief)]
    assert not belief.observed
    with pytest.raises(HandlerError, match="already finished"):
        parser.finish_step(1)
    with pytest.raises(HandlerError, match="before the StepTracks of step 2"):
        parser.finish_step(2)
    parser.on_tracks(source.step_message(2))
    with pytest.raises(HandlerError, match="no likelihood for terminal"):
        parser.on_actions(obs(1, lik[:3], TERMINALS[:3], step=2))


def test_attention_handler(source, compiled):
    att = AttentionHandler("mmia", 1, 0.0, 0, CAM, clock=_zero)
    with pytest.raises(HandlerError, match="before the StepTracks of step 0"):
        att.decide(0)
    att.on_tracks(source.step_message(0))
    d = att.decide(0)
    assert (d.chosen_track_ids, d.reason, d.scores) == ([1], "new-track", [])
    parser = ParserHandler(compiled, TERMINALS, CAM, clock=_zero)
    parser.on_tracks(source.step_message(0))
    for m in parser.finish_step(0):
        if isinstance(m, ActivityBelief):
            att.on_belief(m)
    att.on_tracks(source.step_message(1))
    d = att.decide(1)
    assert [s.track_id for s in d.scores] == [1, 2]
    assert d.reason == "max-mi" and len(d.chosen_track_ids) == 1
    assert codec.decode(codec.encode(d), AttentionDecision) == d
    # After track 2 ends its belief is forgotten, and a late belief for it is dropped.
    parser.on_tracks(source.step_message(1))
    late = next(m for m in parser.finish_step(1)
                if isinstance(m, ActivityBelief) and m.track_id == 2)
    att.on_tracks(source.step_message(3))
    att.on_belief(late)
    assert att.stats()["dropped"] == 1
    d = att.decide(3)
    assert 2 not in [s.track_id for s in d.scores] and d.chosen_track_ids == [3]
    everyone = AttentionHandler("all", 1, camera_id=CAM, clock=_zero)
    everyone.on_tracks(source.step_message(0))
    d = everyone.decide(0)
    assert d.chosen_track_ids == [1, 2] and d.budget == 2
    with pytest.raises(ValueError, match="budget must be"):
        AttentionHandler("mmia", -1)


def test_camera_id_for():
    assert camera_id_for("VIRAT_S_000004") == "VIRAT_S_000004"
    assert camera_id_for("toy clip/2") == "toy_clip_2"
    assert camera_id_for("...") == "camera"
    assert len(camera_id_for("x" * 100)) == 64


def test_attention_bad_belief_is_refused_at_the_decision():
    # The candidate is made as the belief arrives; a bad one still fails the decision,
    # naming the track, as before.
    import pytest

    from stare.attention.base import AttentionError
    from stare.loop.handlers import AttentionHandler
    from stare.schemas.messages import ActivityBelief, StepTracks, TrackBox

    handler = AttentionHandler("mmia", 1, camera_id="c", clock=lambda: 0)
    handler.on_belief(ActivityBelief(
        camera_id="c", step=0, track_id=3, t_ns=0, grammars=["g"], posterior=[1.0],
        prefix_log_likelihood=[0.0], entropy_bits=1.0, expected_entropy_bits=0.5,
        mutual_information_bits=float("nan"), terminals=["a"], next_symbol=[1.0],
        observed=False))
    handler.on_tracks(StepTracks(camera_id="c", step=1, t_ns=0, frame_start=0, frame_end=15,
                                 tracks=[TrackBox(track_id=3, bbox_xywh_px=(0, 0, 1, 1))]))
    with pytest.raises(AttentionError, match="track 3"):
        handler.decide(1)
