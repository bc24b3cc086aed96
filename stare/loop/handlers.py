"""The logic of the attention-loop services, as plain classes: messages in, messages out.

Each handler consumes typed ``stare.schemas.messages`` and returns the messages it
wants published; it never touches Zenoh, threads or clocks of its own (the
publish time comes from the ``clock`` it is given, ``time.time_ns`` by
default). The in-process evaluator (`stare.evaluation.annotations`) calls them directly; a
Zenoh service shell calls the same methods from its worker thread and
publishes what they return on the keys of ``stare.schemas.keys``:

=======================  ===================================  =========================
handler                  consumes                             returns (key)
=======================  ===================================  =========================
AnnotationSourceHandler  (a VIRAT clip)                       StepTracks (tracks)
AttentionHandler         StepTracks, ActivityBelief           AttentionDecision
                                                              (attention)
SimDetectorHandler       AttentionDecision + its StepTracks   ActionLikelihoods
                                                              (actions/{track})
ParserHandler            StepTracks, ActionLikelihoods        ActivityBelief
                                                              (belief/{track}),
                                                              TrackEnded (ended),
                                                              BeliefsDone
                                                              (beliefs-done)
=======================  ===================================  =========================

The loop runs in lockstep, one step ``t`` at a time:

1. the source publishes ``StepTracks(t)``: the tracks visible in the step's
   frames, the tracks that disappeared since ``t - 1`` (``ended_track_ids``)
   and ``final=True`` on the last step;
2. the attention service decides for ``t`` from the beliefs after ``t - 1``:
   tracks without a belief yet (new tracks) are observed first, then the
   policy (`stare.attention.policies`) spends the rest of the budget;
3. the detector publishes ``ActionLikelihoods(t)`` for the chosen tracks only;
4. each parser shard, told by the shell that step ``t``'s observations are in
   (in lockstep: once the detector has answered the decision),
   calls ``finish_step(t)``: every live track of the shard is stepped once
   (with a missing observation where none arrived) and ``ActivityBelief(t)``
   is published per track, ``TrackEnded`` for the tracks that ended, then
   one ``BeliefsDone(t)`` marker;
5. when every shard's ``BeliefsDone(t)`` is in, the source moves to ``t + 1``.

Track lifetime. The source reports a track from the first to the last step
in which it has a box, gaps included (the box is held at the last one seen),
so a tracker that loses a person for a few steps does not split them. A
track listed in ``ended_track_ids`` of ``StepTracks(t)`` was last visible at
``t - 1``: its parser publishes ``TrackEnded`` with ``step = t - 1`` while
finishing step ``t``. On the final step every live track is stepped and then
ended (``TrackEnded.step`` = that step).

Sharding. Parser shard ``shard`` of ``n_shards`` owns the tracks with
``track_id % n_shards == shard`` (track ids are the tracker's integers, so
this is stable across restarts and processes).

Restarts. A parser that meets a track it has no state for opens a fresh
belief. The track is new (first step) if the parser handled the previous
step's ``StepTracks`` and the track was not in it, or the step is 0;
otherwise the parser cannot know what it missed and marks every
``ActivityBelief`` and the ``TrackEnded`` of that track ``reinitialised``.
Steps that never reach a parser (its ``StepTracks`` jump from ``t`` to
``t + 1 + k``) are stepped over for every track it knew, without observations,
so that their beliefs keep the stream's time; those tracks are marked
``reinitialised`` too, and one gone by ``t + 1 + k`` is ended then.

Errors. Programming errors in the loop order (finishing a step twice, a
decision for a step whose tracks never arrived, a decision choosing a track
that is not in the step) raise `HandlerError`. Late or foreign messages (a
belief for an ended track, an observation for another shard's track, a second
observation of one track in one step) are dropped and counted in
``stats()["dropped"]``, as a service must survive them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from stare.attention.base import AttentionError
from stare.attention.policies import Candidate, Policy, make_policy

# The shared pieces and the parser live in sibling modules; this module stays the entry point.
from stare.loop.base import Clock, HandlerError, _Counters, camera_id_for, shard_of
from stare.loop.parser import ParserHandler
from stare.loop.simdetector import SimulatedDetector
from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    CandidateScore,
    Message,
    StepTracks,
    TrackBox,
)
from stare.virat import Clip

__all__ = [
    "AnnotationSourceHandler",
    "AttentionHandler",
    "HandlerError",
    "ParserHandler",
    "SimDetectorHandler",
    "camera_id_for",
    "shard_of",
]

# --------------------------------------------------------------------------- source


@dataclass(frozen=True)
class TrackSpan:
    """A track's first and last step (inclusive) and its activity label."""

    track_id: int
    first_step: int
    last_step: int
    activity: str

    @property
    def n_steps(self) -> int:
        return self.last_step - self.first_step + 1


class AnnotationSourceHandler:
    """Plays a VIRAT clip's person tracks as ``StepTracks``, one per step.

    Also the ground truth for the simulated detector and the evaluator:
    `truth_symbol` (the person's true terminal in a step, see
    `stare.virat.Clip.symbol_in`), `activities` and `spans`.
    """

    def __init__(self, clip: Clip, camera_id: str, step_frames: int = 15, *,
                 clock: Clock = time.time_ns):
        if isinstance(step_frames, bool) or not isinstance(step_frames, int) or step_frames < 1:
            raise ValueError(f"step_frames must be a positive integer, got {step_frames!r}")
        self.clip = clip
        self.camera_id = camera_id
        self.step_frames = step_frames
        self._clock = clock
        self.counters = _Counters()
        records = clip.steps(step_frames)
        self.n_steps = max(1, len(records))
        self._frames = [(r.frame_start, r.frame_end) for r in records] or [(0, 0)]
        boxes: dict[int, dict[int, tuple]] = {}
        for r in records:
            for t in r.tracks:
                boxes.setdefault(t.track_id, {})[r.step] = t.bbox_xywh_px
        self.activities: dict[int, str] = {i: clip.activity_of(i) for i in sorted(boxes)}
        self.spans: dict[int, TrackSpan] = {
            i: TrackSpan(i, min(b), max(b), self.activities[i]) for i, b in sorted(boxes.items())
        }
        # Boxes held through gaps: the last box seen.
        self._box: dict[int, dict[int, tuple]] = {}
        for i, b in boxes.items():
            span, held, last = self.spans[i], {}, None
            for s in range(span.first_step, span.last_step + 1):
                last = b.get(s, last)
                held[s] = last
            self._box[i] = held
        self._symbols: dict[tuple[int, int], str] = {}

    def live_at(self, step: int) -> list[int]:
        """The track ids reported at ``step``, ascending."""
        return [i for i, s in self.spans.items() if s.first_step <= step <= s.last_step]

    def truth_symbol(self, track_id: int, step: int) -> str:
        """The true terminal of ``track_id`` in ``step``."""
        key = (track_id, step)
        symbol = self._symbols.get(key)
        if symbol is None:
            start, end = self._frames[step] if step < len(self._frames) else (
                step * self.step_frames, (step + 1) * self.step_frames)
            symbol = self.clip.symbol_in(track_id, start, end)[0]
            self._symbols[key] = symbol
        return symbol

    def people_at_once(self) -> int:
        """The largest number of tracks reported in one step."""
        return max((len(self.live_at(s)) for s in range(self.n_steps)), default=0)

    def step_message(self, step: int) -> StepTracks:
        """``StepTracks`` of one step."""
        if not 0 <= step < self.n_steps:
            raise HandlerError(f"step {step} is outside the clip (0 .. {self.n_steps - 1})")
        live = self.live_at(step)
        before = set(self.live_at(step - 1)) if step > 0 else set()
        ended = sorted(before - set(live))
        start, end = self._frames[step]
        tracks = [TrackBox(track_id=i, bbox_xywh_px=tuple(float(v) for v in self._box[i][step]))
                  for i in live]
        self.counters.published += 1
        self.counters.last_step = step
        return StepTracks(camera_id=self.camera_id, step=step, t_ns=self._clock(),
                          frame_start=start, frame_end=end, tracks=tracks,
                          ended_track_ids=ended, final=step == self.n_steps - 1,
                          start=step == 0)

    def steps(self) -> Iterator[StepTracks]:
        """Every step's ``StepTracks``, the last with ``final=True``."""
        for step in range(self.n_steps):
            yield self.step_message(step)

    def stats(self) -> dict[str, int | None]:
        return self.counters.as_dict()


# --------------------------------------------------------------------------- detector


class SimDetectorHandler:
    """Answers an attention decision with simulated detections of the chosen tracks.

    ``truth_lookup(track_id, step)`` gives the true terminal (e.g.
    `AnnotationSourceHandler.truth_symbol`); the likelihoods come from
    `stare.loop.simdetector.SimulatedDetector.observe_for`, so they depend only on
    (detector seed, track, step). ``calls`` counts the detections made.
    """

    def __init__(self, detector: SimulatedDetector, truth_lookup: Callable[[int, int], str],
                 camera_id: str, *, source: str = "sim", clock: Clock = time.time_ns):
        self.detector = detector
        self.truth_lookup = truth_lookup
        self.camera_id = camera_id
        self.source = source
        self._clock = clock
        self.calls = 0
        self.counters = _Counters()

    def on_decision(self, decision: AttentionDecision,
                    tracks: StepTracks) -> list[ActionLikelihoods]:
        """``ActionLikelihoods`` for each chosen track, in the decision's order."""
        if decision.step != tracks.step:
            raise HandlerError(
                f"decision for step {decision.step} paired with the tracks of step {tracks.step}")
        self.counters.received += 1
        present = {t.track_id for t in tracks.tracks}
        out = []
        terminals = list(self.detector.alphabet)
        for track_id in decision.chosen_track_ids:
            if track_id not in present:
                raise HandlerError(
                    f"the decision for step {decision.step} chose track {track_id}, which is "
                    "not in that step")
            symbol = self.truth_lookup(track_id, decision.step)
            lik = self.detector.observe_for(track_id, decision.step, symbol)
            self.calls += 1
            out.append(ActionLikelihoods(
                camera_id=self.camera_id, step=decision.step, track_id=track_id,
                t_ns=self._clock(), terminals=terminals, likelihoods=[float(v) for v in lik],
                observed=True, source=self.source))
        self.counters.published += len(out)
        self.counters.last_step = decision.step
        return out

    def stats(self) -> dict[str, int | None]:
        return {**self.counters.as_dict(), "detector_calls": self.calls}


# --------------------------------------------------------------------------- attention


class AttentionHandler:
    """Decides each step whose window is observed, from the latest belief of each track.

    ``policy`` is a name from `stare.attention.policies.POLICIES` (made with ``seed``) or a
    `stare.attention.policies.Policy` object. The decision's ``budget`` is the policy's
    effective budget (for ``all``: the number of tracks).
    """

    def __init__(self, policy: str | Policy, budget: int = 1, min_mi: float = 0.0,
                 seed: int = 0, camera_id: str = "camera", *, clock: Clock = time.time_ns):
        self.policy = policy if isinstance(policy, Policy) else make_policy(policy, seed=seed)
        self.budget = budget
        self.min_mi = min_mi
        self.camera_id = camera_id
        self._clock = clock
        # Check budget and min_mi now rather than at the first decision (a decision with
        # no tracks changes no policy's state).
        self.policy.select({}, budget, min_mi=min_mi)
        self._beliefs: dict[int, ActivityBelief] = {}
        # Each belief's Candidate, made as the belief arrives rather than in the decision,
        # which waits for the step's last belief (None: a bad one; the decision says why).
        self._candidates: dict[int, Candidate | None] = {}
        self._tracks: dict[int, StepTracks] = {}
        self._ended: set[int] = set()
        self.counters = _Counters()

    def on_tracks(self, msg: StepTracks) -> list[Message]:
        """Note the step's tracks; beliefs of ended tracks are forgotten."""
        self.counters.received += 1
        self._tracks[msg.step] = msg
        for old in [s for s in self._tracks if s < msg.step]:
            del self._tracks[old]
        for track_id in msg.ended_track_ids:
            self._beliefs.pop(track_id, None)
            self._candidates.pop(track_id, None)
            self._ended.add(track_id)
        live = {t.track_id for t in msg.tracks}
        self._ended -= live  # a track id that is live again may get beliefs again
        return []

    def on_belief(self, msg: ActivityBelief) -> list[Message]:
        """Keep the newest belief of each track."""
        self.counters.received += 1
        old = self._beliefs.get(msg.track_id)
        if msg.track_id in self._ended or (old is not None and old.step > msg.step):
            self.counters.dropped += 1
            return []
        self._beliefs[msg.track_id] = msg
        try:
            self._candidates[msg.track_id] = Candidate.of(msg.track_id, msg)
        except AttentionError:
            self._candidates[msg.track_id] = None
        return []

    def decide(self, step: int) -> AttentionDecision:
        """The decision for ``step`` (its ``StepTracks`` must have arrived)."""
        msg = self._tracks.get(step)
        if msg is None:
            raise HandlerError(f"decide({step}) before the StepTracks of step {step}")
        live = [t.track_id for t in msg.tracks]
        candidates = {i: self._candidates[i] or Candidate.of(i, self._beliefs[i])
                      for i in live if i in self._beliefs}
        new = [i for i in live if i not in self._beliefs]
        choice = self.policy.select(candidates, self.budget, min_mi=self.min_mi, step=step,
                                    new_track_ids=new)
        scores = [CandidateScore(track_id=s.track_id, score=float(s.score),
                                 mutual_information_bits=s.mutual_information_bits,
                                 expected_entropy_bits=s.expected_entropy_bits,
                                 entropy_bits=s.entropy_bits) for s in choice.scores]
        self.counters.published += 1
        self.counters.last_step = step
        return AttentionDecision(camera_id=self.camera_id, step=step, t_ns=self._clock(),
                                 policy=self.policy.name, budget=choice.budget,
                                 chosen_track_ids=list(choice.chosen_ids), scores=scores,
                                 reason=choice.reason)

    def stats(self) -> dict[str, int | None]:
        return self.counters.as_dict()
