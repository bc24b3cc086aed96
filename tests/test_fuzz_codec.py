"""Fuzzing the message decoders: every payload on every key decodes or raises DecodeError.

Inputs per key (``codec.decode_for_key``, so every kind of key and through it every
message type): random bytes, valid messages with bytes flipped, inserted, deleted or cut
off, well-formed msgpack of the wrong shape, valid messages with one field replaced,
messages from a future schema version (with a field this reader does not know), and
length headers promising far more than the payload holds. `fuzz_settings` sets how many
(``STARE_FUZZ_EXAMPLES``; `make fuzz` runs 10,000 per key). Oversized payloads and
memory are checked on the largest inputs separately.
"""

from __future__ import annotations

import os
import tracemalloc
from datetime import timedelta

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_schemas import _EXAMPLES, STRATEGIES, msgpack_values

from stare.schemas import codec, keys
from stare.schemas.codec import DecodeError
from stare.schemas.messages import SCHEMA_VERSION

#: Examples per fuzz test: a few hundred in `make test`, 10,000 in `make fuzz`.
FUZZ_EXAMPLES = int(os.environ.get("STARE_FUZZ_EXAMPLES", "100"))


def fuzz_settings(**overrides) -> settings:
    """Hypothesis settings of every fuzz test: ``FUZZ_EXAMPLES`` examples, a per-input
    deadline (a slow input fails the test rather than hanging it), no example database,
    derandomized in `make test` (the same inputs each run), random in `make fuzz`."""
    options = {
        "max_examples": FUZZ_EXAMPLES, "deadline": timedelta(seconds=5), "database": None,
        "derandomize": "STARE_FUZZ_EXAMPLES" not in os.environ,
        "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
    }
    options.update(overrides)
    return settings(**options)


KEYS = {
    keys.Kind.TRACKS: keys.tracks("cam0"),
    keys.Kind.ATTENTION: keys.attention("cam0"),
    keys.Kind.ACTIONS: keys.actions("cam0", 7),
    keys.Kind.BELIEF: keys.belief("cam0", 7),
    keys.Kind.TRACK_ENDED: keys.track_ended("cam0"),
    keys.Kind.BELIEFS_DONE: keys.beliefs_done("cam0"),
    keys.Kind.FRAMES: keys.frames("cam0"),
    keys.Kind.PREVIEW: keys.preview("cam0"),
    keys.Kind.CROPS: keys.crops("cam0", 7),
    keys.Kind.STATS: keys.stats("parser", "p0"),
    keys.Kind.HEARTBEAT: keys.heartbeat("parser", "p0"),
}
BY_KEY = pytest.mark.parametrize("key", list(KEYS.values()), ids=[k.value for k in KEYS])


def test_every_message_kind_has_a_key():
    assert set(KEYS) == {k for k in keys.Kind if keys.MESSAGE_TYPE[k] is not None}


def _mutate(data: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (op, position, byte) edits: 0 flip, 1 insert, 2 delete, 3 cut off."""
    out = bytearray(data)
    for op, pos, value in edits:
        if not out:
            break
        pos %= len(out)
        if op == 0:
            out[pos] ^= value or 1
        elif op == 1:
            out.insert(pos, value)
        elif op == 2:
            del out[pos]
        else:
            del out[pos:]
    return bytes(out)


def _raw(msg) -> dict:
    return msgspec.msgpack.decode(codec.encode(msg))


@st.composite
def payloads(draw, type_) -> bytes:
    kind = draw(st.sampled_from(("random", "mutated", "shape", "field", "future", "bomb")))
    if kind == "random":
        return draw(st.binary(max_size=512))
    if kind == "shape":
        return msgspec.msgpack.encode(draw(msgpack_values))
    if kind == "bomb":  # a container header claiming 2**32 - 1 items or bytes
        header = draw(st.sampled_from((b"\xdd", b"\xdf", b"\xc6", b"\xdb")))
        return draw(st.binary(max_size=8)) + header + b"\xff\xff\xff\xff" + draw(
            st.binary(max_size=8))
    msg = draw(STRATEGIES[type_])
    if kind == "mutated":
        edits = draw(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2**16),
                                        st.integers(0, 255)), min_size=1, max_size=4))
        return _mutate(codec.encode(msg), edits)
    fields = _raw(msg)
    if kind == "field":
        fields[draw(st.sampled_from(sorted(fields)))] = draw(msgpack_values)
    else:  # a newer writer: a higher version and a field added in it
        fields["schema"] = SCHEMA_VERSION + draw(st.integers(1, 2**40))
        fields[draw(st.sampled_from(("zone", "colour", "extra_v2")))] = draw(msgpack_values)
    return msgspec.msgpack.encode(fields)


def decodes_or_fails_cleanly(key: str, data: bytes) -> None:
    type_ = keys.message_type_for(key)
    try:
        msg = codec.decode_for_key(key, data, max_bytes=4096)
    except DecodeError as exc:
        assert exc.type_name == type_.__name__
        assert exc.reason in {"malformed", "invalid", "version", "oversized"}
        assert str(exc).startswith(f"cannot decode {type_.__name__}: ") and exc.problem
    else:
        assert isinstance(msg, type_)
        assert codec.validate(msg) == msg


@BY_KEY
@fuzz_settings()
@given(data=st.data())
def test_fuzzed_payloads_decode_or_raise_decode_error(key, data):
    payload = data.draw(payloads(keys.message_type_for(key)))
    decodes_or_fails_cleanly(key, payload)


@BY_KEY
def test_a_future_version_is_reported_as_such(key):
    type_ = keys.message_type_for(key)
    fields = _raw(_EXAMPLES[type_])
    fields["schema"] = SCHEMA_VERSION + 1
    fields["added_in_v2"] = [1, 2, 3]
    with pytest.raises(DecodeError) as info:
        codec.decode_for_key(key, msgspec.msgpack.encode(fields))
    assert info.value.reason == "version"
    assert f"schema version {SCHEMA_VERSION + 1} is newer" in str(info.value)


@BY_KEY
def test_oversized_payloads_are_refused_before_decoding_in_little_memory(key):
    valid = codec.encode(_EXAMPLES[keys.message_type_for(key)])
    big = valid + b"\x00" * (codec.MAX_PAYLOAD_BYTES + 1 - len(valid))
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError) as info:
            codec.decode_for_key(key, big)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.reason == "oversized"
    assert peak < 64 * 1024  # the payload is never copied or parsed


@BY_KEY
def test_the_largest_accepted_garbage_decodes_in_bounded_memory(key):
    """16 MB of nested array headers or of one huge string: an error, in bounded memory."""
    limit = codec.MAX_PAYLOAD_BYTES
    nested = b"\x91" * limit  # [[[[...]]]]: msgspec's depth limit, not a stack overflow
    text = b"\xdb" + (limit - 5).to_bytes(4, "big") + b"a" * (limit - 5)
    for data in (nested, text):
        tracemalloc.start()
        try:
            with pytest.raises(DecodeError):
                codec.decode_for_key(key, data)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 4 * limit
