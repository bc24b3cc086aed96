"""Field checks on messages: out-of-range and inconsistent fields, and error types."""

from __future__ import annotations

import math

import msgspec
import pytest
from schemas_helpers import _EXAMPLES, pack, raw

from stare.schemas import codec
from stare.schemas.codec import DecodeError, decode, encode
from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    Heartbeat,
    Image,
    ServiceStats,
    StepTracks,
    TrackBox,
    TrackEnded,
)

RANGE_ERRORS = [
    (StepTracks, {"step": -1}, r"`int` >= 0 - at `\$\.step`"),
    (StepTracks, {"camera_id": "cam/0"}, r"regex .* at `\$\.camera_id`"),
    (StepTracks, {"camera_id": ""}, r"length >= 1"),
    (StepTracks, {"t_ns": 1.5}, r"Expected `int`, got `float`"),
    (StepTracks, {"final": 1}, r"Expected `bool`"),
    (StepTracks, {"step": True}, r"Expected `int`, got `bool`"),
    (ActionLikelihoods, {"likelihoods": [-0.1, 1.0]}, r">= 0\.0 - at `\$\.likelihoods\[0\]`"),
    (ActionLikelihoods, {"likelihoods": [math.nan, 1.0]}, r">= 0\.0 - at `\$\.likelihoods\[0\]`"),
    (AttentionDecision, {"scores": [{"track_id": 7, "score": math.nan}]},
     r"finite `float` - at `\$\.scores\[0\]\.score`"),
    (ActionLikelihoods, {"terminals": ["", "carry"]}, r"length >= 1"),
    (ActivityBelief, {"posterior": [1.5, -0.5]}, r"<= 1\.0"),
    (ActivityBelief, {"prefix_log_likelihood": [-math.inf, None]}, r"finite `float`"),
    (ActivityBelief, {"entropy_bits": -1e-9}, r"entropy_bits"),
    (ActivityBelief, {"grammars": [], "posterior": [], "prefix_log_likelihood": []},
     r"length >= 1"),
    (AttentionDecision, {"budget": -1}, r"\$\.budget"),
    (BeliefsDone, {"n_shards": 0}, r"`int` >= 1"),
    (Image, {"encoding": "gif"}, r"Invalid enum value 'gif'"),
    (Image, {"width_px": 0}, r"\$\.width_px"),
    (ServiceStats, {"uptime_s": math.inf}, r"finite `float`"),
    (Heartbeat, {"instance": "p0\n"}, r"regex"),
]


@pytest.mark.parametrize(("type_", "change", "problem"), RANGE_ERRORS)
def test_out_of_range_fields_are_rejected(type_, change, problem):
    with pytest.raises(DecodeError, match=problem) as info:
        decode(pack(raw(_EXAMPLES[type_]) | change), type_)
    assert info.value.reason == "invalid"
    assert str(info.value).startswith(f"cannot decode {type_.__name__}: ")


def _track_box(**change):
    return {"tracks": [raw(_EXAMPLES[StepTracks])["tracks"][0] | change]}


CROSS_FIELD_ERRORS = [
    (StepTracks, {"frame_end": 29}, "frame_end 29 < frame_start 30"),
    (StepTracks, {"ended_track_ids": [2, 2]}, "`ended_track_ids` has duplicate entry 2"),
    (StepTracks, {"tracks": _track_box()["tracks"] * 2}, "duplicate entry 7"),
    (StepTracks, _track_box(bbox_xywh_px=[1.0, 2.0, -3.0, 4.0]), "bbox_xywh_px[2]"),
    (StepTracks, _track_box(bbox_xywh_px=[1.0, 2.0, 3.0]), "length 4"),
    (AttentionDecision, {"budget": 0}, "1 chosen tracks exceed budget 0"),
    (AttentionDecision, {"chosen_track_ids": [7, 7], "budget": 2}, "duplicate entry 7"),
    (ActionLikelihoods, {"likelihoods": [0.5]}, "`likelihoods` has 1 entries but `terminals`"),
    (ActionLikelihoods, {"terminals": ["walk", "walk"]}, "`terminals` has duplicate"),
    (ActivityBelief, {"posterior": [0.5, 0.25]}, "`posterior` sums to 0.75"),
    (ActivityBelief, {"posterior": [1.0]}, "`posterior` has 1 entries but `grammars` has 2"),
    (ActivityBelief, {"prefix_log_likelihood": [None]}, "`prefix_log_likelihood` has 1"),
    (ActivityBelief, {"next_symbol": [0.6]}, "`next_symbol` has 1 entries"),
    (ActivityBelief, {"next_symbol": [0.6, 0.6]}, "`next_symbol` sums to 1.2"),
    (BeliefsDone, {"shard": 2}, "shard 2 is not below n_shards 2"),
    (TrackEnded, {"best": "collection"}, "best 'collection' is not one of grammars"),
    (TrackEnded, {"viterbi_symbols": {"x": []}}, "unknown grammars ['x']"),
    (TrackEnded, {"n_observed": 11}, "n_observed 11 > n_steps 10"),
    (TrackEnded, {"final_posterior": [0.9, 0.2]}, "`final_posterior` sums to"),
    (TrackEnded, {"viterbi_log_probability": []}, "`viterbi_log_probability` has 0"),
    (Image, {"data": b"\x00"}, "bgr8 2x1 needs 6 bytes, got 1"),
    (ServiceStats, {"latency_ms_p99": 0.5}, "latency_ms_p99 0.5 < latency_ms_p50 1.0"),
]


@pytest.mark.parametrize(("type_", "change", "problem"), CROSS_FIELD_ERRORS)
def test_inconsistent_fields_are_rejected_on_decode(type_, change, problem):
    with pytest.raises(DecodeError) as info:
        decode(pack(raw(_EXAMPLES[type_]) | change), type_)
    assert problem in str(info.value)
    assert info.value.reason == "invalid"


@pytest.mark.parametrize(
    ("type_", "change", "problem"),
    [case for case in CROSS_FIELD_ERRORS if "tracks" not in case[1]],  # plain values only
)
def test_inconsistent_fields_are_rejected_on_construction(type_, change, problem):
    with pytest.raises(ValueError) as info:
        msgspec.structs.replace(_EXAMPLES[type_], **change)
    assert problem in str(info.value)


def test_validate_catches_ranges_that_construction_does_not():
    msg = Heartbeat(service="parser", instance="p0", t_ns=-5, pid=1)  # no check here
    with pytest.raises(DecodeError, match=r"\$\.t_ns"):
        codec.validate(msg)


def test_decode_error_is_a_value_error_naming_type_and_problem():
    with pytest.raises(ValueError, match=r"cannot decode ActivityBelief: .*truncated"):
        decode(b"\x85", ActivityBelief)


def test_programming_errors_are_type_errors():
    with pytest.raises(TypeError):
        decode(encode(_EXAMPLES[Heartbeat]), dict)
    with pytest.raises(TypeError):
        decode(encode(_EXAMPLES[Heartbeat]), TrackBox)  # nested struct, not a message
    with pytest.raises(TypeError):
        decode("not bytes", Heartbeat)
    with pytest.raises(TypeError):
        decode(5, Heartbeat)
    with pytest.raises(TypeError):
        encode({"service": "x"})
    with pytest.raises(TypeError):
        codec.to_builtins(TrackBox(track_id=1, bbox_xywh_px=(0.0, 0.0, 1.0, 1.0)))

