"""Hypothesis strategies and one fixed example per message type, for the schema tests."""

from __future__ import annotations

import math

import msgspec
import pytest
from hypothesis import strategies as st

from stare.schemas.codec import encode
from stare.schemas.messages import (
    MESSAGE_TYPES,
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    CandidateScore,
    Heartbeat,
    Image,
    ServiceStats,
    StepTracks,
    TrackBox,
    TrackEnded,
)

# --- strategies: one per message type, valid by construction ----------------------------

names = st.from_regex(r"[A-Za-z0-9_-]{1,16}", fullmatch=True)
labels = st.text(min_size=1, max_size=12)
finite = st.floats(allow_nan=False, allow_infinity=False)
nonneg = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
steps = st.integers(0, 2**40)
times = st.integers(0, 2**63)
track_ids = st.integers(0, 2**31)
logs = st.none() | finite
bboxes = st.tuples(finite, finite, nonneg, nonneg)


def distribution(n: int) -> st.SearchStrategy[list[float]]:
    def normalise(weights: list[float]) -> list[float]:
        total = math.fsum(weights)
        return [w / total for w in weights]

    if n == 0:
        return st.just([])
    return st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n).map(normalise)


def common(draw) -> dict:
    return {"camera_id": draw(names), "step": draw(steps), "t_ns": draw(times)}


@st.composite
def step_tracks(draw):
    start = draw(st.integers(0, 10**6))
    ids = draw(st.lists(track_ids, unique=True, max_size=5))
    boxes = [
        TrackBox(track_id=i, bbox_xywh_px=draw(bboxes), position_std_px=draw(nonneg)) for i in ids
    ]
    return StepTracks(
        **common(draw),
        frame_start=start,
        frame_end=start + draw(st.integers(0, 100)),
        tracks=boxes,
        ended_track_ids=draw(st.lists(track_ids, unique=True, max_size=3)),
        final=draw(st.booleans()),
    )


@st.composite
def attention_decisions(draw):
    ids = draw(st.lists(track_ids, unique=True, max_size=5))
    chosen = draw(st.lists(st.sampled_from(ids), unique=True)) if ids else []
    scores = [
        CandidateScore(
            track_id=i,
            score=draw(finite),
            mutual_information_bits=draw(nonneg),
            expected_entropy_bits=draw(nonneg),
            entropy_bits=draw(nonneg),
        )
        for i in ids
    ]
    return AttentionDecision(
        **common(draw),
        policy=draw(labels),
        budget=len(chosen) + draw(st.integers(0, 3)),
        chosen_track_ids=chosen,
        scores=scores,
        reason=draw(st.sampled_from(["", "new-track", "below-min-mi", "max-mi"])),
    )


@st.composite
def action_likelihoods(draw):
    terminals = draw(st.lists(labels, unique=True, max_size=6))
    return ActionLikelihoods(
        **common(draw),
        track_id=draw(track_ids),
        terminals=terminals,
        likelihoods=draw(st.lists(nonneg, min_size=len(terminals), max_size=len(terminals))),
        observed=draw(st.booleans()),
        source=draw(labels),
    )


@st.composite
def activity_beliefs(draw):
    grammars = draw(st.lists(labels, unique=True, min_size=1, max_size=4))
    terminals = draw(st.lists(labels, unique=True, max_size=5))
    n = len(grammars)
    keep_going = draw(st.floats(0.0, 1.0))  # the rest is the probability of ending
    return ActivityBelief(
        **common(draw),
        track_id=draw(track_ids),
        grammars=grammars,
        posterior=draw(distribution(n)),
        prefix_log_likelihood=draw(st.lists(logs, min_size=n, max_size=n)),
        entropy_bits=draw(nonneg),
        expected_entropy_bits=draw(nonneg),
        mutual_information_bits=draw(nonneg),
        terminals=terminals,
        next_symbol=[p * keep_going for p in draw(distribution(len(terminals)))],
        observed=draw(st.booleans()),
        reinitialised=draw(st.booleans()),
    )


@st.composite
def beliefs_done(draw):
    n_shards = draw(st.integers(1, 8))
    return BeliefsDone(
        **common(draw),
        shard=draw(st.integers(0, n_shards - 1)),
        n_shards=n_shards,
        track_ids=draw(st.lists(track_ids, unique=True, max_size=5)),
    )


@st.composite
def track_ended(draw):
    grammars = draw(st.lists(labels, unique=True, min_size=1, max_size=4))
    n = len(grammars)
    n_steps = draw(st.integers(0, 1000))
    parsed = draw(st.lists(st.sampled_from(grammars), unique=True))
    return TrackEnded(
        **common(draw),
        track_id=draw(track_ids),
        grammars=grammars,
        final_posterior=draw(distribution(n)),
        sentence_log_likelihood=draw(st.lists(logs, min_size=n, max_size=n)),
        best=draw(st.sampled_from(grammars)),
        viterbi_symbols={g: draw(st.lists(labels, max_size=4)) for g in parsed},
        viterbi_log_probability=draw(st.lists(logs, min_size=n, max_size=n)),
        n_steps=n_steps,
        n_observed=draw(st.integers(0, n_steps)),
        reinitialised=draw(st.booleans()),
    )


@st.composite
def images(draw):
    encoding = draw(st.sampled_from(["jpeg", "png", "mono8", "rgb8", "bgr8"]))
    w, h = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    channels = {"mono8": 1, "rgb8": 3, "bgr8": 3}.get(encoding)
    size = w * h * channels if channels else draw(st.integers(0, 64))
    return Image(
        **common(draw),
        frame_index=draw(st.integers(0, 10**6)),
        region_xywh_px=draw(bboxes),
        width_px=w,
        height_px=h,
        encoding=encoding,
        data=draw(st.binary(min_size=size, max_size=size)),
        track_id=draw(st.none() | track_ids),
    )


@st.composite
def service_stats(draw):
    p50 = draw(st.none() | st.floats(0, 1e6))
    p99 = None if p50 is None else p50 + draw(st.floats(0, 1e6))
    return ServiceStats(
        camera_id=draw(names),
        service=draw(names),
        instance=draw(names),
        t_ns=draw(times),
        uptime_s=draw(nonneg),
        received=draw(st.integers(0, 2**40)),
        published=draw(st.integers(0, 2**40)),
        decode_errors=draw(st.integers(0, 2**20)),
        dropped=draw(st.integers(0, 2**20)),
        last_step=draw(st.none() | steps),
        latency_ms_p50=p50,
        latency_ms_p99=p99,
        extra=draw(st.dictionaries(labels, finite, max_size=3)),
    )


@st.composite
def heartbeats(draw):
    return Heartbeat(
        service=draw(names),
        instance=draw(names),
        t_ns=draw(times),
        pid=draw(st.integers(0, 2**22)),
        step=draw(st.none() | steps),
    )


STRATEGIES = {
    StepTracks: step_tracks(),
    AttentionDecision: attention_decisions(),
    ActionLikelihoods: action_likelihoods(),
    ActivityBelief: activity_beliefs(),
    BeliefsDone: beliefs_done(),
    TrackEnded: track_ended(),
    Image: images(),
    ServiceStats: service_stats(),
    Heartbeat: heartbeats(),
}
TYPES = pytest.mark.parametrize("type_", MESSAGE_TYPES, ids=lambda t: t.__name__)


# One fixed valid instance of each type, to corrupt in the tests below.
_EXAMPLES = {
    StepTracks: StepTracks(
        camera_id="cam0", step=3, t_ns=10, frame_start=30, frame_end=40,
        tracks=[TrackBox(track_id=7, bbox_xywh_px=(1.0, 2.0, 30.0, 60.0))],
        ended_track_ids=[2],
    ),
    AttentionDecision: AttentionDecision(
        camera_id="cam0", step=3, t_ns=11, policy="max-mi", budget=1, chosen_track_ids=[7],
        scores=[CandidateScore(track_id=7, score=0.4, mutual_information_bits=0.4,
                               expected_entropy_bits=0.6, entropy_bits=1.0)],
        reason="max-mi",
    ),
    ActionLikelihoods: ActionLikelihoods(
        camera_id="cam0", step=3, track_id=7, t_ns=12, terminals=["walk", "carry"],
        likelihoods=[0.9, 0.1], observed=True, source="oracle",
    ),
    ActivityBelief: ActivityBelief(
        camera_id="cam0", step=3, track_id=7, t_ns=13, grammars=["delivery", "other"],
        posterior=[0.75, 0.25], prefix_log_likelihood=[-1.5, None], entropy_bits=0.81,
        expected_entropy_bits=0.5, mutual_information_bits=0.31, terminals=["walk", "carry"],
        next_symbol=[0.6, 0.3], observed=True,
    ),
    BeliefsDone: BeliefsDone(
        camera_id="cam0", step=3, t_ns=14, shard=1, n_shards=2, track_ids=[7]
    ),
    TrackEnded: TrackEnded(
        camera_id="cam0", step=9, track_id=7, t_ns=15, grammars=["delivery", "other"],
        final_posterior=[0.9, 0.1], sentence_log_likelihood=[-4.0, None], best="delivery",
        viterbi_symbols={"delivery": ["walk", "carry", "walk"]},
        viterbi_log_probability=[-5.0, None], n_steps=10, n_observed=4,
    ),
    Image: Image(
        camera_id="cam0", step=3, t_ns=16, frame_index=35, region_xywh_px=(0.0, 0.0, 2.0, 1.0),
        width_px=2, height_px=1, encoding="bgr8", data=bytes(range(6)), track_id=7,
    ),
    ServiceStats: ServiceStats(
        camera_id="cam0", service="parser", instance="p0", t_ns=17, uptime_s=1.5, received=4,
        published=4, last_step=3, latency_ms_p50=1.0, latency_ms_p99=2.5,
        extra={"states": 120.0},
    ),
    Heartbeat: Heartbeat(service="parser", instance="p0", t_ns=18, pid=4242, step=3),
}


def raw(msg) -> dict:
    """A message as the plain msgpack map it travels as, to corrupt past the constructor."""
    return msgspec.msgpack.decode(encode(msg))


def pack(obj) -> bytes:
    return msgspec.msgpack.encode(obj)


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text()
    | st.binary(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=12,
)

