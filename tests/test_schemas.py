"""Messages and codec: round trips, and malformed payloads raising DecodeError only."""

from __future__ import annotations

import json
import math
import pickle

import pytest
from hypothesis import given
from hypothesis import strategies as st
from schemas_helpers import _EXAMPLES, STRATEGIES, TYPES, msgpack_values, pack, raw

from stare.schemas import codec
from stare.schemas.codec import MAX_PAYLOAD_BYTES, DecodeError, decode, encode
from stare.schemas.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    BeliefsDone,
    Heartbeat,
    Image,
    StepTracks,
)
from stare.schemas.types import log_from_wire, log_to_wire


def test_every_type_has_a_strategy_and_an_example():
    assert set(STRATEGIES) == set(MESSAGE_TYPES) == set(_EXAMPLES)


# --- round trips -----------------------------------------------------------------------


@TYPES
@given(data=st.data())
def test_msgpack_round_trip(type_, data):
    msg = data.draw(STRATEGIES[type_])
    assert decode(encode(msg), type_) == msg
    assert codec.validate(msg) == msg


@TYPES
@given(data=st.data())
def test_builtins_and_json_round_trip(type_, data):
    msg = data.draw(STRATEGIES[type_])
    text = json.dumps(codec.to_builtins(msg), allow_nan=False)
    assert codec.from_builtins(json.loads(text), type_) == msg


@TYPES
def test_examples_round_trip_and_carry_the_version(type_):
    msg = _EXAMPLES[type_]
    assert msg.schema == SCHEMA_VERSION == type_.SCHEMA_VERSION
    assert decode(encode(msg), type_) == msg
    assert decode(bytearray(encode(msg)), type_) == msg
    assert decode(memoryview(encode(msg)), type_) == msg


def test_decode_accepts_a_zenoh_style_payload():
    class Payload:  # zenoh.ZBytes is not a buffer but has to_bytes()
        def __init__(self, data: bytes):
            self._data = data

        def to_bytes(self) -> bytes:
            return self._data

    msg = _EXAMPLES[Heartbeat]
    assert decode(Payload(encode(msg)), Heartbeat) == msg


def test_decode_accepts_a_real_zenoh_payload():
    zenoh = pytest.importorskip("zenoh")  # only ZBytes: no session is opened
    msg = _EXAMPLES[StepTracks]
    assert decode(zenoh.ZBytes(encode(msg)), StepTracks) == msg


def test_decode_error_survives_pickling():
    error = DecodeError("StepTracks", "invalid", "bad step")
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.type_name, copy.reason, copy.problem, str(copy)) == (
        "StepTracks", "invalid", "bad step", "cannot decode StepTracks: bad step"
    )


def test_messages_are_frozen():
    with pytest.raises(AttributeError):
        _EXAMPLES[StepTracks].step = 4


def test_log_values_travel_as_none_for_minus_infinity():
    assert log_to_wire(-math.inf) is None
    assert log_to_wire(-2.5) == -2.5
    assert log_from_wire(None) == -math.inf
    assert log_from_wire(-2.5) == -2.5
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            log_to_wire(bad)


def test_beliefs_done_counts_tracks():
    assert _EXAMPLES[BeliefsDone].n_tracks == 1


def test_decoders_are_cached_per_type():
    assert codec._decoder(StepTracks) is codec._decoder(StepTracks)
    assert codec._decoder(StepTracks) is not codec._decoder(Heartbeat)


# --- bad payloads: DecodeError and nothing else -----------------------------------------


def decodes_or_fails_cleanly(data: bytes, type_) -> None:
    try:
        msg = decode(data, type_)
    except DecodeError as exc:
        assert type_.__name__ in str(exc)
        assert exc.reason in {"malformed", "invalid", "version", "oversized"}
    else:
        assert codec.validate(msg) == msg


@TYPES
@given(data=st.binary(max_size=256))
def test_garbage_bytes_raise_decode_error_only(type_, data):
    decodes_or_fails_cleanly(data, type_)


@TYPES
@given(value=msgpack_values)
def test_well_formed_msgpack_of_the_wrong_shape_raises_decode_error(type_, value):
    decodes_or_fails_cleanly(pack(value), type_)


@TYPES
@given(data=st.data())
def test_replacing_one_field_raises_decode_error_or_stays_valid(type_, data):
    fields = raw(_EXAMPLES[type_])
    name = data.draw(st.sampled_from(sorted(fields)))
    fields[name] = data.draw(msgpack_values)
    decodes_or_fails_cleanly(pack(fields), type_)


@TYPES
def test_every_truncation_raises_decode_error(type_):
    data = encode(_EXAMPLES[type_])
    for end in range(len(data)):
        with pytest.raises(DecodeError, match=type_.__name__) as info:
            decode(data[:end], type_)
        assert info.value.reason == "malformed"


@TYPES
@given(data=st.data())
def test_flipped_bytes_raise_decode_error_or_stay_valid(type_, data):
    encoded = bytearray(encode(_EXAMPLES[type_]))
    at = data.draw(st.integers(0, len(encoded) - 1))
    encoded[at] ^= data.draw(st.integers(1, 255))
    decodes_or_fails_cleanly(bytes(encoded), type_)


@TYPES
def test_deeply_nested_payloads_raise_decode_error(type_):
    deep = b"\x91" * 100_000 + b"\x00"  # [[[...[0]...]]]
    for data in (deep, b"\x81\xa6schema" + deep, b"\x82\xa5other" + deep + b"\xa6schema\x02"):
        with pytest.raises(DecodeError):
            decode(data, type_)


def test_oversized_payload_is_refused_before_decoding():
    data = encode(_EXAMPLES[Heartbeat])
    with pytest.raises(DecodeError, match="exceeds limit") as info:
        decode(data, Heartbeat, max_bytes=len(data) - 1)
    assert info.value.reason == "oversized"
    assert decode(data, Heartbeat, max_bytes=len(data)) == _EXAMPLES[Heartbeat]
    with pytest.raises(DecodeError, match=f"{MAX_PAYLOAD_BYTES + 1} bytes"):
        decode(bytes(MAX_PAYLOAD_BYTES + 1), Image)


@TYPES
def test_unknown_fields_are_rejected(type_):
    fields = raw(_EXAMPLES[type_]) | {"surprise": 1}
    with pytest.raises(DecodeError, match="unknown field `surprise`") as info:
        decode(pack(fields), type_)
    assert info.value.reason == "invalid"


def test_unknown_fields_in_nested_structs_are_rejected():
    fields = raw(_EXAMPLES[StepTracks])
    fields["tracks"][0]["colour"] = "red"
    with pytest.raises(DecodeError, match="unknown field `colour`"):
        decode(pack(fields), StepTracks)


@TYPES
def test_a_newer_schema_version_is_rejected(type_):
    fields = raw(_EXAMPLES[type_])
    for newer in ({"schema": SCHEMA_VERSION + 1}, {"schema": SCHEMA_VERSION + 1, "added": [1]}):
        with pytest.raises(DecodeError, match="schema version 2 is newer") as info:
            decode(pack(fields | newer), type_)
        assert info.value.reason == "version"
        with pytest.raises(DecodeError, match="schema version 2 is newer"):
            codec.from_builtins(fields | newer, type_)


def test_schema_version_zero_is_invalid_and_a_missing_one_means_current():
    fields = raw(_EXAMPLES[Heartbeat])
    with pytest.raises(DecodeError, match=r"\$\.schema") as info:
        decode(pack(fields | {"schema": 0}), Heartbeat)
    assert info.value.reason == "invalid"
    del fields["schema"]
    assert decode(pack(fields), Heartbeat) == _EXAMPLES[Heartbeat]

