"""Every message exchanged over Zenoh, defined once.

Each message is a frozen msgspec Struct sent as a msgpack map (see ``stare.schemas.codec``).
Conventions:

* ``t_ns`` is the publish time (UNIX epoch, ns); ``step`` the attention-loop step; every
  message names its ``camera_id`` (and ``track_id`` when it concerns one person) so one
  step can be traced from the source to the final result.
* Units and frames are in field names: ``*_px`` full-frame pixels, ``*_bits`` entropies in
  bits, ``*_log_*``/``log_*`` natural logs (``None`` = -inf), ``*_ms``, ``*_s``.
* ``schema`` is the wire-format version, the same for all types (``SCHEMA_VERSION``). A
  reader rejects a message from a newer writer: decoding raises ``DecodeError``, and the
  service counts it in ``ServiceStats.decode_errors`` and drops it.
* Ranges are checked by msgspec on decode (see ``stare.schemas.types``); relations between fields
  (equal lengths, unique ids, sums to one) by ``__post_init__``, which runs both when a
  message is built and when it is decoded.
* Entropies and mutual information are >= 0: producers clamp round-off (``max(0.0, x)``).
* ``origin`` is the header the publishing service stamps on every message (`Origin`): who
  sent it, which incarnation of that process, and its number in that publisher's stream,
  so that every consumer can count what it missed (`stare.services.runtime.accounting`).
  It is None only for messages built outside a service (tests, files written by tools).
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal

from msgspec import Meta, Struct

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

SCHEMA_VERSION = 1


class Origin(Struct, frozen=True, forbid_unknown_fields=True, array_like=True):
    """The message header: ``publisher`` (``service/instance``) numbers what it sends.

    ``seq`` counts 0, 1, 2... per publisher and stream, a stream being the key with its
    track chunk as a wildcard (`stare.schemas.keys.stream`: every ``belief/{track}`` of a
    camera is one stream, so a track whose every message was lost is still a gap).
    ``epoch`` names the publisher process's incarnation (its start time, ns): a restart is
    a new epoch whose ``seq`` starts again at 0, never a number going back. Sent as a
    three-element array (about 30 bytes).
    """

    publisher: Label
    epoch: TimeNs
    seq: Count


class Message(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base of every top-level message: the wire-format version and the `Origin` header."""

    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    schema: Annotated[int, Meta(ge=1, le=SCHEMA_VERSION)] = SCHEMA_VERSION
    origin: Origin | None = None


# --- the attention loop ---------------------------------------------------------------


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


# --- pixels (provisional: the frame, preview and crop publishers refine these) --------

#: Encoded formats, or raw 8-bit pixels row-major with no padding.
ImageEncoding = Literal["jpeg", "png", "mono8", "rgb8", "bgr8"]
_RAW_CHANNELS = {"mono8": 1, "rgb8": 3, "bgr8": 3}


class Image(Message, kw_only=True):
    """A full frame, a preview, or a crop around ``track_id``.

    ``region_xywh_px`` is the part of the full frame shown (the whole frame for frames and
    previews), scaled to ``width_px`` x ``height_px``.

    ``zoom`` is output px per full-frame px, never above 1 (nothing is upsampled): the
    preview scale, 1 for full frames, the ePTZ window's zoom for crops (the window is
    resized with its aspect kept and padded, see `stare.vision.windows`); ``None`` if unknown.
    ``final`` marks the ingest's end of stream on ``keys.preview``: no pixels (jpeg with
    empty ``data``), ``frame_index`` = the stream's frame count, ``step`` its last step.
    """

    camera_id: Name
    step: Step
    t_ns: TimeNs
    frame_index: Count
    region_xywh_px: BBox
    width_px: Annotated[int, Meta(ge=1)]
    height_px: Annotated[int, Meta(ge=1)]
    encoding: ImageEncoding
    data: bytes
    track_id: TrackId | None = None
    zoom: Annotated[float, Meta(gt=0.0, le=1.0)] | None = None
    final: bool = False

    def __post_init__(self):
        channels = _RAW_CHANNELS.get(self.encoding)
        if channels is not None:
            expected = self.width_px * self.height_px * channels
            if len(self.data) != expected:
                raise ValueError(
                    f"{self.encoding} {self.width_px}x{self.height_px} needs {expected} bytes, "
                    f"got {len(self.data)}"
                )


# --- operations -----------------------------------------------------------------------


class StreamLoss(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """What one consumer missed of one publisher's stream (see `Origin`).

    ``missed``: messages never received, summed over ``gaps`` jumps in ``seq`` (those of
    a restarted publisher's new epoch included); ``joined_at``: the ``seq`` of the first
    message seen when it was above 0 (the consumer joined late, or missed the stream's
    start: those messages are in ``missed`` too); ``duplicates``: a ``seq`` at or behind
    one already seen; ``refused``: messages received but refused by the consumer, by
    reason (``future`` steps, ``behind``, a ``foreign`` source...). ``first_t_ns`` and
    ``last_t_ns`` are when the first and last of these were noticed (the consumer's
    clock); ``step`` is the step of the message that revealed the last gap, if it has one.
    """

    stream: Text
    publisher: Label
    missed: Count = 0
    gaps: Count = 0
    joined_at: Count | None = None
    duplicates: Count = 0
    refused: dict[Label, Count] = {}
    first_t_ns: TimeNs | None = None
    last_t_ns: TimeNs | None = None
    step: Step | None = None

    @property
    def lost(self) -> int:
        """Messages this consumer did not take: missed, doubled or refused."""
        return self.missed + self.duplicates + sum(self.refused.values())


class StreamSeen(Struct, frozen=True, forbid_unknown_fields=True, array_like=True):
    """How far one consumer got in one publisher's stream: ``next_seq`` is one past the
    last ``seq`` it received of that publisher's incarnation ``epoch``. Against the
    publisher's own count (`ServiceStats.sent`) it shows what never arrived at the end of
    a stream, which no later message can reveal as a gap."""

    stream: Text
    publisher: Label
    epoch: TimeNs
    next_seq: Count


class ServiceStats(Message, kw_only=True):
    """Periodic counters of one service instance; latencies are ``None`` before any sample.

    ``sequenced`` counts the messages received with an `Origin` (checked for gaps),
    ``unsequenced`` those without; ``losses`` lists every stream with anything in
    `StreamLoss.lost` (the first 64 by size; ``loss_streams`` says how many there are).
    ``final`` marks the last stats of a process, sent as it stops cleanly: the counts that
    prove what it received. ``sent`` is what this process published per stream (this
    epoch, data streams only), ``seen`` how far it got in each stream it received, and
    ``subscribed`` the key expressions it listens to: together they show a stream's lost
    tail (`stare.services.launcher_report`).
    """

    camera_id: Name
    service: Name
    instance: Name
    t_ns: TimeNs
    uptime_s: NonNegative
    received: Count = 0
    published: Count = 0
    decode_errors: Count = 0
    dropped: Count = 0
    last_step: Step | None = None
    latency_ms_p50: NonNegative | None = None
    latency_ms_p99: NonNegative | None = None
    extra: dict[Label, Finite] = {}
    sequenced: Count = 0
    unsequenced: Count = 0
    losses: Annotated[list[StreamLoss], Meta(max_length=64)] = []
    loss_streams: Count = 0
    final: bool = False
    sent: dict[Text, Count] = {}
    seen: Annotated[list[StreamSeen], Meta(max_length=256)] = []
    subscribed: Annotated[list[Text], Meta(max_length=256)] = []

    def __post_init__(self):
        p50, p99 = self.latency_ms_p50, self.latency_ms_p99
        if p50 is not None and p99 is not None and p99 < p50:
            raise ValueError(f"latency_ms_p99 {p99} < latency_ms_p50 {p50}")


class Heartbeat(Message, kw_only=True):
    """Liveness and progress: ``step`` is the last step handled (``None`` before the first)."""

    service: Name
    instance: Name
    t_ns: TimeNs
    pid: Count
    step: Step | None = None


#: Every top-level message type, in the order the loop produces them.
MESSAGE_TYPES: tuple[type[Message], ...] = (
    StepTracks,
    AttentionDecision,
    ActionLikelihoods,
    ActivityBelief,
    BeliefsDone,
    TrackEnded,
    Image,
    ServiceStats,
    Heartbeat,
)
