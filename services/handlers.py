"""The logic of the attention-loop services, as plain classes: messages in, messages out.

Each handler consumes typed ``schemas.messages`` and returns the messages it
wants published; it never touches Zenoh, threads or clocks of its own (the
publish time comes from the ``clock`` it is given, ``time.time_ns`` by
default). The in-process evaluator (`stare.evaluate`) calls them directly; a
Zenoh service shell calls the same methods from its worker thread and
publishes what they return on the keys of ``schemas.keys``:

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
   policy (`stare.attention`) spends the rest of the budget;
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

Errors. Programming errors in the loop order (finishing a step twice, a
decision for a step whose tracks never arrived, a decision choosing a track
that is not in the step) raise `HandlerError`. Late or foreign messages (a
belief for an ended track, an observation for another shard's track, a second
observation of one track in one step) are dropped and counted in
``stats()["dropped"]``, as a service must survive them.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    CandidateScore,
    Message,
    StepTracks,
    TrackBox,
    TrackEnded,
)
from schemas.types import log_to_wire
from stare.attention import Candidate, Policy, make_policy
from stare.belief import ActivityBelief as Belief
from stare.compiled import CompiledGrammar
from stare.grammar import Grammar
from stare.simdetector import SimulatedDetector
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

Clock = Callable[[], int]


class HandlerError(RuntimeError):
    """A handler was driven out of the loop order (see the module docstring)."""


def shard_of(track_id: int, n_shards: int) -> int:
    """The parser shard that owns ``track_id``: ``track_id % n_shards``."""
    return int(track_id) % int(n_shards)


_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def camera_id_for(name: str) -> str:
    """A key-safe camera id from a clip name (``[A-Za-z0-9_-]``, at most 64 characters)."""
    safe = _UNSAFE.sub("_", name).strip("_")[:64]
    return safe or "camera"


class _Counters:
    def __init__(self) -> None:
        self.received = 0
        self.published = 0
        self.dropped = 0
        self.last_step: int | None = None

    def as_dict(self) -> dict[str, int | None]:
        return {"received": self.received, "published": self.published,
                "dropped": self.dropped, "last_step": self.last_step}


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
                          ended_track_ids=ended, final=step == self.n_steps - 1)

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
    `stare.simdetector.SimulatedDetector.observe_for`, so they depend only on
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


# --------------------------------------------------------------------------- parser


@dataclass
class _TrackState:
    belief: Belief
    first_step: int
    reinitialised: bool
    n_steps: int = 0
    n_observed: int = 0
    last_step: int | None = None


class ParserHandler:
    """Activity beliefs of the tracks of one parser shard.

    ``grammars`` are shared by every track (pass `CompiledGrammar` objects for
    ``alphabet`` to compile once); ``prune``, ``max_states``, ``priors``,
    ``confusion`` and ``observation`` go to every `stare.belief.ActivityBelief`. ``viterbi=False``
    skips the Viterbi parse at the end of a track (it costs about as much as
    the whole incremental parse): ``TrackEnded.viterbi_symbols`` is then empty
    and ``viterbi_log_probability`` all ``None``, which then means "not
    computed", not "impossible".
    """

    def __init__(
        self,
        grammars: Sequence[CompiledGrammar | Grammar],
        alphabet: Sequence[str],
        camera_id: str,
        shard: int = 0,
        n_shards: int = 1,
        *,
        prune: float = 1e-12,
        max_states: int | None = None,
        priors: Mapping[str, float] | None = None,
        confusion: np.ndarray | None = None,
        observation: str = "soft",
        viterbi: bool = True,
        clock: Clock = time.time_ns,
    ):
        if isinstance(n_shards, bool) or not isinstance(n_shards, int) or n_shards < 1:
            raise ValueError(f"n_shards must be a positive integer, got {n_shards!r}")
        if isinstance(shard, bool) or not isinstance(shard, int) or not 0 <= shard < n_shards:
            raise ValueError(f"shard must be an integer in [0, {n_shards}), got {shard!r}")
        self.alphabet = tuple(alphabet)
        self.compiled = tuple(g if isinstance(g, CompiledGrammar)
                              else CompiledGrammar(g, self.alphabet) for g in grammars)
        self.camera_id = camera_id
        self.shard, self.n_shards = shard, n_shards
        self._options = {"priors": priors, "confusion": confusion, "prune": prune,
                         "max_states": max_states, "observation": observation}
        # Build one belief now so that bad options fail at construction.
        probe = Belief(self.compiled, self.alphabet, **self._options)
        self.grammar_names = probe.grammar_names
        self.viterbi = bool(viterbi)
        self._clock = clock
        self._index = {a: i for i, a in enumerate(self.alphabet)}
        self._tracks: dict[int, _TrackState] = {}
        self._pending: dict[int, StepTracks] = {}  # step -> its StepTracks, until finished
        self._observations: dict[int, dict[int, np.ndarray]] = {}  # step -> track -> lik
        self._last_tracks_step: int | None = None
        self._previous_live: set[int] = set()
        self._finished: int | None = None
        self.counters = _Counters()

    def owns(self, track_id: int) -> bool:
        return shard_of(track_id, self.n_shards) == self.shard

    @property
    def live_track_ids(self) -> list[int]:
        return sorted(self._tracks)

    def on_tracks(self, msg: StepTracks) -> list[Message]:
        """Note the step's tracks; beliefs of new tracks are opened. Publishes nothing."""
        self.counters.received += 1
        if self._finished is not None and msg.step <= self._finished:
            self.counters.dropped += 1
            return []
        live = {t.track_id for t in msg.tracks if self.owns(t.track_id)}
        saw_previous = self._last_tracks_step == msg.step - 1
        for track_id in sorted(live - self._tracks.keys()):
            fresh = msg.step == 0 or (saw_previous and track_id not in self._previous_live)
            self._tracks[track_id] = _TrackState(
                Belief(self.compiled, self.alphabet, **self._options), msg.step,
                reinitialised=not fresh)
        self._pending[msg.step] = msg
        self._last_tracks_step = msg.step
        self._previous_live = live
        return []

    def on_actions(self, msg: ActionLikelihoods) -> list[Message]:
        """Buffer one observation for its step. Publishes nothing."""
        self.counters.received += 1
        late = self._finished is not None and msg.step <= self._finished
        if late or not self.owns(msg.track_id):
            self.counters.dropped += 1
            return []
        step_obs = self._observations.setdefault(msg.step, {})
        if msg.track_id in step_obs:
            self.counters.dropped += 1
            return []
        if not msg.observed:
            return []  # an explicit "not looked at": a missing observation
        step_obs[msg.track_id] = self._reorder(msg)
        return []

    def _reorder(self, msg: ActionLikelihoods) -> np.ndarray:
        if tuple(msg.terminals) == self.alphabet:
            return np.asarray(msg.likelihoods, dtype=float)
        missing = [a for a in self.alphabet if a not in msg.terminals]
        if missing:
            raise HandlerError(
                f"observation of track {msg.track_id} at step {msg.step} has no likelihood "
                f"for terminal {missing[0]!r} (it gives {', '.join(msg.terminals)})")
        where = {a: i for i, a in enumerate(msg.terminals)}
        return np.array([msg.likelihoods[where[a]] for a in self.alphabet], dtype=float)

    def finish_step(self, step: int) -> list[Message]:
        """Step every live track once; beliefs, ended tracks and the ``BeliefsDone`` marker."""
        if self._finished is not None and step <= self._finished:
            raise HandlerError(f"step {step} is already finished (last: {self._finished})")
        msg = self._pending.pop(step, None)
        if msg is None:
            raise HandlerError(f"finish_step({step}) before the StepTracks of step {step}")
        for old in [s for s in self._pending if s < step]:
            del self._pending[old]
        observations = self._observations.pop(step, {})
        for old in [s for s in self._observations if s < step]:
            self.counters.dropped += len(self._observations.pop(old))
        now = self._clock()
        out: list[Message] = []
        for track_id in msg.ended_track_ids:
            state = self._tracks.pop(track_id, None)
            if state is not None:
                out.append(self._ended(track_id, state, now))
        live = sorted({t.track_id for t in msg.tracks if self.owns(t.track_id)})
        beliefs = []
        for track_id in live:
            state = self._tracks[track_id]
            lik = observations.pop(track_id, None)
            s = state.belief.step(lik)
            state.n_steps += 1
            state.n_observed += lik is not None
            state.last_step = step
            beliefs.append(self._belief_message(track_id, step, s, state, now))
        self.counters.dropped += len(observations)  # observations of tracks not live here
        out = beliefs + out
        if msg.final:
            for track_id in list(self._tracks):
                out.append(self._ended(track_id, self._tracks.pop(track_id), now))
        out.append(BeliefsDone(camera_id=self.camera_id, step=step, t_ns=now, shard=self.shard,
                               n_shards=self.n_shards, track_ids=live))
        self._finished = step
        self.counters.published += len(out)
        self.counters.last_step = step
        return out

    def _belief_message(self, track_id, step, s, state: _TrackState, now) -> ActivityBelief:
        next_symbol = [min(1.0, max(0.0, float(p))) for p in s.next_symbol]
        total = math.fsum(next_symbol)
        if total > 1.0:
            next_symbol = [p / total for p in next_symbol]
        return ActivityBelief(
            camera_id=self.camera_id, step=step, track_id=track_id, t_ns=now,
            grammars=list(s.grammars), posterior=_distribution(s.posterior),
            prefix_log_likelihood=[log_to_wire(s.prefix_log_likelihood[g]) for g in s.grammars],
            entropy_bits=max(0.0, float(s.entropy_bits)),
            expected_entropy_bits=max(0.0, float(s.expected_entropy_bits)),
            mutual_information_bits=max(0.0, float(s.mutual_information_bits)),
            terminals=list(s.alphabet), next_symbol=next_symbol, observed=s.observed,
            reinitialised=state.reinitialised,
            phase_information_bits=max(0.0, float(s.phase_information_bits)))

    def _ended(self, track_id: int, state: _TrackState, now: int) -> TrackEnded:
        final = state.belief.final(viterbi=self.viterbi)
        names = self.grammar_names
        symbols: dict[str, list[str]] = {}
        logp: list[float | None] = [None] * len(names)
        if self.viterbi:
            for k, name in enumerate(names):
                v = final["viterbi"][name]
                logp[k] = log_to_wire(v["log_probability"])
                if v["symbols"]:
                    symbols[name] = list(v["symbols"])
        posterior = _distribution([final["posterior"][n] for n in names])
        last = state.last_step if state.last_step is not None else state.first_step
        return TrackEnded(
            camera_id=self.camera_id, step=last, track_id=track_id, t_ns=now,
            grammars=list(names), final_posterior=posterior,
            sentence_log_likelihood=[log_to_wire(final["sentence_log_likelihood"][n])
                                     for n in names],
            best=final["best"], viterbi_symbols=symbols, viterbi_log_probability=logp,
            n_steps=state.n_steps, n_observed=state.n_observed,
            reinitialised=state.reinitialised)

    def stats(self) -> dict[str, int | None]:
        return {**self.counters.as_dict(), "live_tracks": len(self._tracks)}


def _distribution(p) -> list[float]:
    """Probabilities as plain floats in [0, 1] summing to 1 (round-off removed)."""
    a = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    return [float(v) for v in a / a.sum()]


# --------------------------------------------------------------------------- attention


class AttentionHandler:
    """Decides each step whose window is observed, from the latest belief of each track.

    ``policy`` is a name from `stare.attention.POLICIES` (made with ``seed``) or a
    `stare.attention.Policy` object. The decision's ``budget`` is the policy's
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
        return []

    def decide(self, step: int) -> AttentionDecision:
        """The decision for ``step`` (its ``StepTracks`` must have arrived)."""
        msg = self._tracks.get(step)
        if msg is None:
            raise HandlerError(f"decide({step}) before the StepTracks of step {step}")
        live = [t.track_id for t in msg.tracks]
        candidates = {i: Candidate.of(i, self._beliefs[i]) for i in live if i in self._beliefs}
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
