"""Messages and codec: round trips, and every way a payload can be wrong."""

from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas import codec, export
from schemas.codec import MAX_PAYLOAD_BYTES, DecodeError, decode, encode
from schemas.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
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
from schemas.types import log_from_wire, log_to_wire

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


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text()
    | st.binary(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=12,
)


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


# --- exported JSON schemas and the import boundary --------------------------------------


def test_checked_in_json_schemas_are_current():
    stale = export.stale_files()
    assert not stale, f"stale JSON schemas {stale}: run `python -m schemas.export`"


@TYPES
def test_json_schema_lists_every_field(type_):
    schema = json.loads(export.render(type_))
    definition = schema["$defs"][type_.__name__]
    assert set(definition["properties"]) == set(type_.__struct_fields__)
    assert definition["additionalProperties"] is False


def test_export_check_and_write(tmp_path, capsys):
    assert export.main(["--check", "--dir", str(tmp_path)]) == 1
    assert "stale" in capsys.readouterr().err
    (tmp_path / "Removed.json").write_text("{}\n")
    assert export.main(["--dir", str(tmp_path)]) == 0
    assert not (tmp_path / "Removed.json").exists()
    assert export.main(["--check", "--dir", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{t.__name__}.json" for t in MESSAGE_TYPES)
    text = (tmp_path / "StepTracks.json").read_text()
    assert text.endswith("}\n") and text == export.render(StepTracks)


def test_schemas_does_not_import_zenoh():
    code = "import sys, schemas, schemas.export; sys.exit('zenoh' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
