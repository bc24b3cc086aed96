"""`ParserHandler`: one parser shard's activity beliefs (loop order: see `stare.loop.handlers`).

Split from `stare.loop.handlers` because it alone carries the belief and end-of-track bookkeeping.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stare.belief import ActivityBelief as Belief
from stare.belief.shared import step_shared
from stare.belief.thesis import INFORMATION_MODELS, with_information
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.loop.base import Clock, HandlerError, _Counters, shard_of
from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    BeliefsDone,
    Message,
    StepTracks,
    TrackEnded,
)
from stare.schemas.types import log_to_wire

#: Lost steps a parser steps its tracks over (missing observations) after a gap; a longer
#: gap re-initialises them instead.
MAX_RESYNC_STEPS = 1000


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
    ``alphabet`` to compile once); ``prune``, ``max_states``, ``group_prune``,
    ``merge_origins``, ``priors``, ``confusion`` and ``observation`` go to every
    `stare.belief.ActivityBelief`. ``viterbi=False``
    skips the Viterbi parse at the end of a track (it costs about as much as
    the whole incremental parse): ``TrackEnded.viterbi_symbols`` is then empty
    and ``viterbi_log_probability`` all ``None``, which then means "not
    computed", not "impossible". ``information="thesis"`` publishes the thesis's estimate
    of the expected entropy and MI (`stare.belief.thesis`, for ``mmia-thesis``) instead of
    the exact ones.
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
        group_prune: float = 0.0,
        merge_origins: bool = False,
        priors: Mapping[str, float] | None = None,
        confusion: np.ndarray | None = None,
        observation: str = "soft",
        viterbi: bool = True,
        information: str = "exact",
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
                         "max_states": max_states, "group_prune": group_prune,
                         "merge_origins": merge_origins,
                         "observation": observation}
        # Build one belief now so that bad options fail at construction.
        probe = Belief(self.compiled, self.alphabet, **self._options)
        self.grammar_names = probe.grammar_names
        self.viterbi = bool(viterbi)
        if information not in INFORMATION_MODELS:
            raise ValueError(f"information must be one of {', '.join(INFORMATION_MODELS)}, "
                             f"got {information!r}")
        self.information = information
        self._clock = clock
        self._index = {a: i for i, a in enumerate(self.alphabet)}
        self._tracks: dict[int, _TrackState] = {}
        self._pending: dict[int, StepTracks] = {}  # step -> its StepTracks, until finished
        self._observations: dict[int, dict[int, np.ndarray]] = {}  # step -> track -> lik
        self._last_tracks_step: int | None = None
        self._previous_live: set[int] = set()
        # step -> (steps missed just before it, the known tracks it resynchronises)
        self._skips: dict[int, tuple[int, set[int]]] = {}
        self.skipped_steps = 0
        self.last_gap: tuple[int, int, list[int]] | None = None  # (step, missed, tracks)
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
        last = self._last_tracks_step
        if last is not None and msg.step > last + 1 and self._tracks:
            self._resynchronise(msg.step, msg.step - last - 1)
        for track_id in sorted(live - self._tracks.keys()):
            fresh = msg.step == 0 or (saw_previous and track_id not in self._previous_live)
            self._tracks[track_id] = _TrackState(
                Belief(self.compiled, self.alphabet, **self._options), msg.step,
                reinitialised=not fresh)
        self._pending[msg.step] = msg
        self._last_tracks_step = msg.step
        self._previous_live = live
        return []

    def _resynchronise(self, step: int, missed: int) -> None:
        """The ``missed`` steps before ``step`` never came (a gap in the tracks stream, a
        stall past the lease): every track known before them is marked ``reinitialised``
        (its belief is not the one a clean run would have), is stepped over them with
        missing observations when ``step`` is finished, so that its belief keeps the
        stream's time (past `MAX_RESYNC_STEPS` it gets a fresh belief instead); one that
        is gone by ``step`` ended in a lost step and is ended then."""
        self.skipped_steps += missed
        for state in self._tracks.values():
            state.reinitialised = True
            if missed > MAX_RESYNC_STEPS:  # stepping that far would stall the shard
                state.belief = Belief(self.compiled, self.alphabet, **self._options)
                state.first_step, state.n_steps, state.n_observed = step, 0, 0
        self._skips[step] = (0 if missed > MAX_RESYNC_STEPS else missed, set(self._tracks))
        self.last_gap = (step, missed, sorted(self._tracks))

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
        live = sorted({t.track_id for t in msg.tracks if self.owns(t.track_id)})
        missed, known = self._skips.pop(step, (0, set()))
        for old in [s for s in self._skips if s < step]:
            del self._skips[old]
        gone = known.difference(live)  # ended in a step that never came
        for track_id in [*msg.ended_track_ids, *sorted(gone.difference(msg.ended_track_ids))]:
            state = self._tracks.pop(track_id, None)
            if state is not None:
                out.append(self._ended(track_id, state, now))
        states = [self._tracks[track_id] for track_id in live]
        behind = [state for track_id, state in zip(live, states, strict=True) if track_id in known]
        for _ in range(missed):  # the lost steps, as missing observations
            step_shared([state.belief for state in behind], [None] * len(behind))
        for state in behind:
            state.n_steps += missed
        liks = [observations.pop(track_id, None) for track_id in live]
        # Tracks in the same state with the same observation (most unobserved ones) are
        # stepped once (stare.belief.shared).
        stepped = step_shared([state.belief for state in states], liks, self._information)
        beliefs = []
        for track_id, state, lik, s in zip(live, states, liks, stepped, strict=True):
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

    def _information(self, belief: Belief, state):
        return with_information(belief, state, self.information)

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
        return {**self.counters.as_dict(), "live_tracks": len(self._tracks),
                "skipped_steps": self.skipped_steps}


def _distribution(p) -> list[float]:
    """Probabilities as plain floats in [0, 1] summing to 1 (round-off removed)."""
    a = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    return [float(v) for v in a / a.sum()]
