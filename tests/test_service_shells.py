"""The parser and attention service shells' step rules, in process and without Zenoh.

A fake service records what the shell publishes, counts and refuses, so each rule (a step
finishes once its chosen tracks are answered, far-future steps are refused, a stray step 0
does not wipe the beliefs, a parser back from a stall resynchronises) is checked alone.
"""

from __future__ import annotations

import time

import pytest
from zenoh_fixtures import ROOT

from stare.schemas.messages import ActivityBelief, AttentionDecision, BeliefsDone, TrackEnded

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"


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
