"""Key expressions: builders, validation, parsing, message types and QoS."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.schemas import codec, keys
from stare.schemas.keys import ANY, QOS, Kind, parse
from stare.schemas.messages import (
    MESSAGE_TYPES,
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    Heartbeat,
    Image,
    ServiceStats,
    StepTracks,
    TrackEnded,
)

# builder, arguments, expected key, kind, parsed fields
CASES = [
    (keys.tracks, ("cam0",), "stare/cam0/tracks", Kind.TRACKS, {"camera": "cam0"}),
    (keys.attention, ("cam0",), "stare/cam0/attention", Kind.ATTENTION, {"camera": "cam0"}),
    (keys.actions, ("cam0", 7), "stare/cam0/actions/7", Kind.ACTIONS,
     {"camera": "cam0", "track": 7}),
    (keys.actions_all, ("cam0",), "stare/cam0/actions/*", Kind.ACTIONS,
     {"camera": "cam0", "track": ANY}),
    (keys.belief, ("cam0", 0), "stare/cam0/belief/0", Kind.BELIEF,
     {"camera": "cam0", "track": 0}),
    (keys.belief_all, ("cam0",), "stare/cam0/belief/*", Kind.BELIEF,
     {"camera": "cam0", "track": ANY}),
    (keys.track_ended, ("cam0",), "stare/cam0/ended", Kind.TRACK_ENDED, {"camera": "cam0"}),
    (keys.beliefs_done, ("cam0",), "stare/cam0/beliefs-done", Kind.BELIEFS_DONE,
     {"camera": "cam0"}),
    (keys.frames, ("cam0",), "stare/cam0/frames", Kind.FRAMES, {"camera": "cam0"}),
    (keys.preview, ("cam0",), "stare/cam0/preview", Kind.PREVIEW, {"camera": "cam0"}),
    (keys.crops, ("cam0", 12), "stare/cam0/crops/12", Kind.CROPS,
     {"camera": "cam0", "track": 12}),
    (keys.crops_all, ("cam0",), "stare/cam0/crops/*", Kind.CROPS,
     {"camera": "cam0", "track": ANY}),
    (keys.stats, ("parser", "p-1"), "stare/@stats/parser/p-1", Kind.STATS,
     {"service": "parser", "instance": "p-1"}),
    (keys.stats_all, (), "stare/@stats/*/*", Kind.STATS, {"service": ANY, "instance": ANY}),
    (keys.stats_all, ("parser",), "stare/@stats/parser/*", Kind.STATS,
     {"service": "parser", "instance": ANY}),
    (keys.heartbeat, ("source", "s_0"), "stare/@heartbeat/source/s_0", Kind.HEARTBEAT,
     {"service": "source", "instance": "s_0"}),
    (keys.heartbeat_all, (), "stare/@heartbeat/*/*", Kind.HEARTBEAT,
     {"service": ANY, "instance": ANY}),
    (keys.liveliness, ("source", "s0"), "stare/@live/source/s0", Kind.LIVELINESS,
     {"service": "source", "instance": "s0"}),
    (keys.liveliness_all, ("source",), "stare/@live/source/*", Kind.LIVELINESS,
     {"service": "source", "instance": ANY}),
]
CASE_IDS = [f"{c[0].__name__}{c[1]}" for c in CASES]


@pytest.mark.parametrize(("builder", "args", "key", "kind", "fields"), CASES, ids=CASE_IDS)
def test_builders_and_parse(builder, args, key, kind, fields):
    assert builder(*args) == key
    parsed = parse(key)
    assert parsed == (kind, fields)
    got_kind, got_fields = parsed  # unpacks as (kind, fields)
    assert got_kind is kind and parsed.fields == got_fields


def test_every_kind_has_a_builder_case():
    assert {c[3] for c in CASES} == set(Kind)


def test_camera_all_and_everything():
    assert keys.camera_all("cam0") == "stare/cam0/**"
    assert keys.everything() == ("stare/**", "stare/@stats/*/*", "stare/@heartbeat/*/*")


BAD_NAMES = ["", "a/b", "*", "**", "$*", "a$b", "a#b", "a?b", "a b", "a.b", "@stats", "cam\n",
             "é", "x" * 65, None, 3, b"cam"]
CAMERA_BUILDERS = [keys.tracks, keys.attention, keys.actions_all, keys.belief_all,
                   keys.track_ended, keys.beliefs_done, keys.frames, keys.preview, keys.crops_all,
                   keys.camera_all]
TRACK_BUILDERS = [keys.actions, keys.belief, keys.crops]
SERVICE_BUILDERS = [keys.stats, keys.heartbeat, keys.liveliness]


@pytest.mark.parametrize("bad", BAD_NAMES, ids=repr)
def test_bad_names_are_rejected_naming_the_value(bad):
    for builder in CAMERA_BUILDERS:
        with pytest.raises(ValueError, match=r"bad camera id") as info:
            builder(bad)
        assert repr(bad) in str(info.value)
    for builder in TRACK_BUILDERS:
        with pytest.raises(ValueError, match=r"bad camera id"):
            builder(bad, 1)
    for builder in SERVICE_BUILDERS:
        with pytest.raises(ValueError, match=r"bad service name"):
            builder(bad, "i0")
        with pytest.raises(ValueError, match=r"bad instance name"):
            builder("svc", bad)
    for builder in (keys.stats_all, keys.heartbeat_all, keys.liveliness_all):
        if bad is None:  # None means every service
            continue
        with pytest.raises(ValueError, match=r"bad service name"):
            builder(bad)


def test_longest_allowed_name_is_accepted():
    assert keys.tracks("x" * 64) == f"stare/{'x' * 64}/tracks"


@pytest.mark.parametrize("bad", [-1, True, False, 1.0, "3", None, ANY])
def test_bad_track_ids_are_rejected(bad):
    for builder in TRACK_BUILDERS:
        with pytest.raises(ValueError, match="bad track id"):
            builder("cam0", bad)


@pytest.mark.parametrize(
    "key",
    [
        "", "stare", "stare/", "other/cam0/tracks", "stare/cam0", "stare/cam0/unknown",
        "stare/cam0/tracks/extra", "stare/cam0/actions", "stare/cam0/actions/007",
        "stare/cam0/actions/-1", "stare/cam0/actions/x", "stare/cam0/actions/**",
        "stare/*/tracks", "stare/c.d/tracks", "stare/@stats/parser", "stare/@stats/a/b/c",
        "stare/@other/a/b", "stare/@stats/a$/b", "stare//tracks", "stare/cam0//tracks",
        "stare/**", None, 5,
    ],
)
def test_parse_rejects_foreign_keys(key):
    with pytest.raises(ValueError):
        parse(key)
    with pytest.raises(ValueError):
        keys.message_type_for(key)


names = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
track_ids = st.integers(0, 2**63)


@given(camera=names, track=track_ids, service=names, instance=names)
def test_parse_inverts_every_builder(camera, track, service, instance):
    rebuild = {
        Kind.TRACKS: lambda f: keys.tracks(f["camera"]),
        Kind.ATTENTION: lambda f: keys.attention(f["camera"]),
        Kind.ACTIONS: lambda f: keys.actions(f["camera"], f["track"]),
        Kind.BELIEF: lambda f: keys.belief(f["camera"], f["track"]),
        Kind.TRACK_ENDED: lambda f: keys.track_ended(f["camera"]),
        Kind.BELIEFS_DONE: lambda f: keys.beliefs_done(f["camera"]),
        Kind.FRAMES: lambda f: keys.frames(f["camera"]),
        Kind.PREVIEW: lambda f: keys.preview(f["camera"]),
        Kind.CROPS: lambda f: keys.crops(f["camera"], f["track"]),
        Kind.STATS: lambda f: keys.stats(f["service"], f["instance"]),
        Kind.HEARTBEAT: lambda f: keys.heartbeat(f["service"], f["instance"]),
        Kind.LIVELINESS: lambda f: keys.liveliness(f["service"], f["instance"]),
    }
    built = [
        keys.tracks(camera), keys.attention(camera), keys.actions(camera, track),
        keys.belief(camera, track), keys.track_ended(camera), keys.beliefs_done(camera),
        keys.frames(camera), keys.preview(camera), keys.crops(camera, track),
        keys.stats(service, instance), keys.heartbeat(service, instance),
        keys.liveliness(service, instance),
    ]
    assert [parse(k).kind for k in built] == list(Kind)
    for key in built:
        kind, fields = parse(key)
        assert rebuild[kind](fields) == key
        assert fields.get("track", track) == track
        assert fields.get("camera", camera) == camera


EXPECTED_TYPES = {
    Kind.TRACKS: StepTracks,
    Kind.ATTENTION: AttentionDecision,
    Kind.ACTIONS: ActionLikelihoods,
    Kind.BELIEF: ActivityBelief,
    Kind.TRACK_ENDED: TrackEnded,
    Kind.BELIEFS_DONE: BeliefsDone,
    Kind.FRAMES: Image,
    Kind.PREVIEW: Image,
    Kind.CROPS: Image,
    Kind.STATS: ServiceStats,
    Kind.HEARTBEAT: Heartbeat,
    Kind.LIVELINESS: None,
}


@pytest.mark.parametrize(("builder", "args", "key", "kind", "fields"), CASES, ids=CASE_IDS)
def test_message_type_for_every_key(builder, args, key, kind, fields):
    assert keys.message_type_for(key) is EXPECTED_TYPES[kind]


def test_every_message_type_has_a_key():
    assert set(keys.MESSAGE_TYPE) == set(Kind)
    assert {t for t in keys.MESSAGE_TYPE.values() if t} == set(MESSAGE_TYPES)


def test_decode_for_key():
    msg = Heartbeat(service="parser", instance="p0", t_ns=1, pid=2)
    assert codec.decode_for_key(keys.heartbeat("parser", "p0"), codec.encode(msg)) == msg
    with pytest.raises(codec.DecodeError, match="cannot decode StepTracks"):
        codec.decode_for_key(keys.tracks("cam0"), codec.encode(msg))
    with pytest.raises(ValueError, match="no message payload"):
        codec.decode_for_key(keys.liveliness("parser", "p0"), b"")
    with pytest.raises(ValueError, match="unrecognised"):
        codec.decode_for_key("stare/cam0/nothing", codec.encode(msg))


BULK = {Kind.FRAMES, Kind.PREVIEW, Kind.CROPS, Kind.STATS, Kind.HEARTBEAT}
LOOP = {Kind.TRACKS, Kind.ATTENTION, Kind.ACTIONS, Kind.BELIEF, Kind.BELIEFS_DONE}
PRIORITIES = ["real_time", "interactive_high", "interactive_low", "data_high", "data",
              "data_low", "background"]


def test_qos_table():
    assert set(QOS) == set(Kind)
    assert {k for k, q in QOS.items() if q.droppable} == BULK
    for kind, qos in QOS.items():
        assert qos.priority in PRIORITIES
        assert qos.congestion_control == ("drop" if kind in BULK else "block")
        assert qos.reliable == (kind not in BULK)
    rank = PRIORITIES.index
    for loop in LOOP:
        assert QOS[loop].priority == "interactive_high"
        assert all(rank(QOS[loop].priority) < rank(QOS[bulk].priority) for bulk in BULK)
    assert rank(QOS[Kind.TRACK_ENDED].priority) < rank(QOS[Kind.FRAMES].priority)
    assert keys.qos_for(keys.belief("cam0", 3)) is QOS[Kind.BELIEF]


# --- against zenoh's own key-expression rules (no session needed) ----------------------


@pytest.fixture(scope="module")
def zenoh():
    return pytest.importorskip("zenoh")


@pytest.mark.parametrize(("builder", "args", "key", "kind", "fields"), CASES, ids=CASE_IDS)
def test_keys_are_canonical_zenoh_key_expressions(zenoh, builder, args, key, kind, fields):
    assert str(zenoh.KeyExpr(key)) == key
    assert zenoh.KeyExpr.autocanonize(key) == key


def test_qos_names_map_onto_zenoh(zenoh):
    for qos in QOS.values():
        assert isinstance(getattr(zenoh.Priority, qos.priority.upper()), zenoh.Priority)
        congestion = getattr(zenoh.CongestionControl, qos.congestion_control.upper())
        assert isinstance(congestion, zenoh.CongestionControl)


def test_wildcards_match_what_they_should(zenoh):
    def includes(expr: str, key: str) -> bool:
        return zenoh.KeyExpr(expr).includes(zenoh.KeyExpr(key))

    assert includes(keys.actions_all("cam0"), keys.actions("cam0", 5))
    assert not includes(keys.actions_all("cam0"), keys.actions("cam1", 5))
    assert not includes(keys.actions_all("cam0"), keys.belief("cam0", 5))
    assert includes(keys.belief_all("cam0"), keys.belief("cam0", 5))
    assert includes(keys.crops_all("cam0"), keys.crops("cam0", 5))
    assert includes(keys.stats_all(), keys.stats("parser", "p0"))
    assert includes(keys.stats_all("parser"), keys.stats("parser", "p0"))
    assert not includes(keys.stats_all("source"), keys.stats("parser", "p0"))
    assert includes(keys.liveliness_all(), keys.liveliness("parser", "p0"))
    assert includes(keys.camera_all("cam0"), keys.track_ended("cam0"))
    # '@' chunks are verbatim: camera wildcards never reach service-level topics.
    assert not includes(keys.camera_all("cam0"), keys.stats("parser", "p0"))
    assert not includes("stare/**", keys.heartbeat("parser", "p0"))
    samples = [case[2] for case in CASES if "*" not in case[2] and case[3] != Kind.LIVELINESS]
    for key in samples:
        assert sum(includes(expr, key) for expr in keys.everything()) == 1, key
    assert not any(includes(e, keys.liveliness("a", "b")) for e in keys.everything())
