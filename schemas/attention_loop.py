"""The attention loop's messages: tracks, decisions, likelihoods, beliefs and results.

They follow the conventions of ``stare.schemas.messages``, which re-exports them.
"""

from __future__ import annotations

import math
from typing import Annotated

from msgspec import Meta, Struct

from stare.schemas.header import Message
from stare.schemas.types import (
    PROBABILITY_SUM_TOLERANCE,
    BBox,
    Bits,
    Count,
    Finite,
    Label,
    LogValue,
    Name,
    NonNegative,
    Probability,
    Step,
    Text,
    TimeNs,
    TrackId,
    check_distribution,
    check_same_length,
    check_unique,
)


class TrackBox(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One tracked person in one step."""

    track_id: TrackId
    bbox_xywh_px: BBox
    position_std_px: NonNegative = 0.0


class StepTracks(Message, kw_only=True):
    """The source's tracks for one step, covering video frames [frame_start, frame_end).

    ``ended_track_ids`` are tracks the tracker dropped at this step; their parsers publish
    ``TrackEnded``. ``final`` marks the end of the stream (the step may have no tracks).
    ``start`` marks the first step of a stream: a restarted source says so explicitly, and
    consumers start afresh only then (or after a ``final``), never because a step number
    went back (a stray step 0 mid-stream is refused and counted).
    """

    camera_id: Name
    step: Step
    t_ns: TimeNs
    frame_start: Count
    frame_end: Count
    tracks: list[TrackBox]
    ended_track_ids: list[TrackId] = []
    final: bool = False
    start: bool = False

    def __post_init__(self):
        if self.frame_end < self.frame_start:
            raise ValueError(f"frame_end {self.frame_end} < frame_start {self.frame_start}")
        check_unique("tracks[].track_id", (t.track_id for t in self.tracks))
        check_unique("ended_track_ids", self.ended_track_ids)


class CandidateScore(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How a policy rated one track: ``mutual_information_bits`` = entropy - expected."""

    track_id: TrackId
    score: Finite
    mutual_information_bits: Bits = 0.0
    expected_entropy_bits: Bits = 0.0
    entropy_bits: Bits = 0.0


class AttentionDecision(Message, kw_only=True):
    """Which tracks are observed at ``step`` (at most ``budget`` of them), and why."""

    camera_id: Name
    step: Step
    t_ns: TimeNs
    policy: Label
    budget: Count
    chosen_track_ids: list[TrackId]
    scores: list[CandidateScore] = []
    reason: Text = ""

    def __post_init__(self):
        check_unique("chosen_track_ids", self.chosen_track_ids)
        check_unique("scores[].track_id", (s.track_id for s in self.scores))
        if len(self.chosen_track_ids) > self.budget:
            raise ValueError(
                f"{len(self.chosen_track_ids)} chosen tracks exceed budget {self.budget}"
            )


class ActionLikelihoods(Message, kw_only=True):
    """Detector output for one track at one step: likelihood of each terminal.

    ``observed`` is False when the track was not looked at (then the likelihoods are
    uninformative, e.g. all 1.0).
    """

    camera_id: Name
    step: Step
    track_id: TrackId
    t_ns: TimeNs
    terminals: list[Label]
    likelihoods: list[NonNegative]
    observed: bool
    source: Label

    def __post_init__(self):
        check_unique("terminals", self.terminals)
        check_same_length("likelihoods", self.likelihoods, "terminals", self.terminals)


class ActivityBelief(Message, kw_only=True):
    """A track's parser state after ``step``: posterior over grammars and what comes next.

    ``next_symbol`` is the predicted distribution over ``terminals`` (the remainder of one
    is the probability that the activity ends). ``reinitialised`` says the parser state was
    lost and rebuilt, so the history before this step is missing.
    ``phase_information_bits`` is what the next report would tell about the person's true
    next symbol (`stare.belief`), used by mmia with a phase weight.
    """

    camera_id: Name
    step: Step
    track_id: TrackId
    t_ns: TimeNs
    grammars: Annotated[list[Label], Meta(min_length=1)]
    posterior: list[Probability]
    prefix_log_likelihood: list[LogValue]
    entropy_bits: Bits
    expected_entropy_bits: Bits
    mutual_information_bits: Bits
    terminals: list[Label]
    next_symbol: list[Probability]
    observed: bool
    reinitialised: bool = False
    phase_information_bits: Bits = 0.0

    def __post_init__(self):
        check_unique("grammars", self.grammars)
        check_unique("terminals", self.terminals)
        check_same_length("posterior", self.posterior, "grammars", self.grammars)
        check_same_length(
            "prefix_log_likelihood", self.prefix_log_likelihood, "grammars", self.grammars
        )
        check_same_length("next_symbol", self.next_symbol, "terminals", self.terminals)
        check_distribution("posterior", self.posterior)
        if math.fsum(self.next_symbol) > 1.0 + PROBABILITY_SUM_TOLERANCE:
            raise ValueError(f"`next_symbol` sums to {math.fsum(self.next_symbol)!r} > 1")


class BeliefsDone(Message, kw_only=True):
    """Published by parser shard ``shard`` of ``n_shards`` after all its beliefs of ``step``.

    The loop advances once every shard has reported the step; ``track_ids`` are the tracks
    whose ``ActivityBelief`` this shard published for it.
    """

    camera_id: Name
    step: Step
    t_ns: TimeNs
    shard: Count = 0
    n_shards: Annotated[int, Meta(ge=1)] = 1
    track_ids: list[TrackId] = []

    def __post_init__(self):
        if self.shard >= self.n_shards:
            raise ValueError(f"shard {self.shard} is not below n_shards {self.n_shards}")
        check_unique("track_ids", self.track_ids)

    @property
    def n_tracks(self) -> int:
        return len(self.track_ids)


class TrackEnded(Message, kw_only=True):
    """Final result for a track whose last step was ``step``.

    ``viterbi_symbols`` maps a grammar to its most likely terminal sequence (grammars
    without a parse are absent); ``best`` is the grammar with the highest posterior.
    """

    camera_id: Name
    step: Step
    track_id: TrackId
    t_ns: TimeNs
    grammars: Annotated[list[Label], Meta(min_length=1)]
    final_posterior: list[Probability]
    sentence_log_likelihood: list[LogValue]
    best: Label
    viterbi_symbols: dict[Label, list[Label]]
    viterbi_log_probability: list[LogValue]
    n_steps: Count
    n_observed: Count
    reinitialised: bool = False

    def __post_init__(self):
        check_unique("grammars", self.grammars)
        check_same_length("final_posterior", self.final_posterior, "grammars", self.grammars)
        check_same_length(
            "sentence_log_likelihood", self.sentence_log_likelihood, "grammars", self.grammars
        )
        check_same_length(
            "viterbi_log_probability", self.viterbi_log_probability, "grammars", self.grammars
        )
        check_distribution("final_posterior", self.final_posterior)
        if self.best not in self.grammars:
            raise ValueError(f"best {self.best!r} is not one of grammars {self.grammars!r}")
        unknown = sorted(set(self.viterbi_symbols) - set(self.grammars))
        if unknown:
            raise ValueError(f"`viterbi_symbols` has unknown grammars {unknown!r}")
        if self.n_observed > self.n_steps:
            raise ValueError(f"n_observed {self.n_observed} > n_steps {self.n_steps}")
