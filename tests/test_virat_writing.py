"""Writing VIRAT annotation files and reading them back, hand-made and generated."""


import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.virat import (
    TERMINALS,
    Clip,
    EventRecord,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    clip_files,
    format_mapping,
    load_clip,
    write_clip,
)

# --------------------------------------------------------------------------- writing


def test_write_read_round_trip(tmp_path):
    objects = [
        ObjectRecord(4, 2, 7, (-3, 5, 10, 20), ObjectType.PERSON),
        ObjectRecord(0, 1, 7, (1, 2, 3, 4), ObjectType.BIKE),
        ObjectRecord(4, 2, 8, (-2, 5, 10, 20), ObjectType.PERSON),
    ]
    events = [
        EventRecord(3, EventType.GET_OUT_OF_VEHICLE, 2, 7, 8, 7, (0, 0, 5, 5)),
        EventRecord(3, EventType.GET_OUT_OF_VEHICLE, 2, 7, 8, 8, (0, 1, 5, 5)),
    ]
    mapping = [MappingRecord(3, EventType.GET_OUT_OF_VEHICLE, 2, 7, 8, (0, 4))]
    for ending in ("\r\n", "\n"):
        files = write_clip(
            tmp_path / f"gen{len(ending)}", objects, events, mapping, line_ending=ending
        )
        assert files == clip_files(tmp_path / f"gen{len(ending)}")
        clip = load_clip(files.prefix)
        assert clip.issues == ()
        assert list(clip.objects) == objects
        assert list(clip.events) == events
        assert list(clip.mapping) == mapping
        raw = files.mapping.read_bytes()
        assert raw == f"3 6 2 7 8 2 1 0 0 0 1{ending}".encode()
        copy = write_clip(tmp_path / f"copy{len(ending)}", clip)
        assert load_clip(copy.prefix) == Clip.from_records(
            objects, events, mapping, name=f"copy{len(ending)}", files=copy
        )
    empty = write_clip(tmp_path / "empty", [])
    assert empty.events.read_bytes() == b"" and load_clip(empty.prefix).objects == ()
    with pytest.raises(ValueError, match="line_ending"):
        write_clip(tmp_path / "bad", objects, line_ending="\r")
    with pytest.raises(ValueError, match="either a Clip"):
        write_clip(tmp_path / "bad", clip, events)
    assert format_mapping(mapping, n_flags=6, line_ending="\n") == "3 6 2 7 8 2 1 0 0 0 1 0\n"


small = st.integers(0, 40)
box = st.tuples(st.integers(-50, 2000), st.integers(-50, 2000), small, small)


@st.composite
def clip_records(draw):
    person_ids = draw(st.lists(st.integers(0, 12), unique=True, max_size=4))
    objects = []
    for object_id in person_ids:
        frames = draw(st.lists(st.integers(0, 200), unique=True, min_size=1, max_size=8))
        kind = draw(st.sampled_from(list(ObjectType)))
        objects += [ObjectRecord(object_id, len(frames), f, draw(box), kind) for f in frames]
    mapping, events = [], []
    for event_id in draw(st.lists(st.integers(0, 20), unique=True, max_size=4)):
        kind = draw(st.sampled_from(list(EventType)))
        start = draw(st.integers(0, 200))
        end = start + draw(st.integers(0, 30))
        ids = draw(st.lists(st.sampled_from(person_ids), unique=True)) if person_ids else []
        mapping.append(MappingRecord(event_id, kind, end - start + 1, start, end, ids))
        for frame in sorted(draw(st.sets(st.integers(start, end), min_size=1, max_size=3))):
            events.append(
                EventRecord(event_id, kind, end - start + 1, start, end, frame, draw(box))
            )
    return objects, events, mapping


@given(clip_records())
def test_generated_records_round_trip(tmp_path_factory, records):
    objects, events, mapping = records
    prefix = tmp_path_factory.mktemp("rt") / "clip"
    write_clip(prefix, objects, events, mapping)
    clip = load_clip(prefix)
    assert clip.issues == ()
    assert (list(clip.objects), list(clip.events), list(clip.mapping)) == records
    steps = clip.steps(7)
    for s in steps:
        assert all(t.symbol in TERMINALS for t in s.tracks)

