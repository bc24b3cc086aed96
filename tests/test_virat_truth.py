"""VIRAT per-step ground truth: overlapping events, activity labels and step grouping."""


import numpy as np
import pytest
from virat_helpers import mapping_line, person_rows, runs, write

from stare.virat import (
    COLLECTION,
    DELIVERY,
    EVENT_SYMBOLS,
    OTHER,
    TERMINALS,
    WANDER,
    Clip,
    EventRecord,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    load_clip,
)

# --------------------------------------------------------------------------- truth


def test_overlapping_events_most_recent_start_wins(tmp_path):
    mapping = (
        mapping_line(0, 3, 10, 100, {1, 2})  # open 10..100
        + mapping_line(1, 4, 40, 59, {1, 2})  # close 40..59, starts later: wins while it runs
        + mapping_line(2, 9, 45, 80, {1})  # carrying: ignored for symbols
        + mapping_line(3, 5, 70, 75, {2})  # getin of the other person
        + mapping_line(4, 1, 40, 44, {1})  # load, same start as 1, higher id wins the tie
    )
    prefix = write(
        tmp_path,
        "ov",
        objects=person_rows(1, range(0, 120)) + person_rows(2, [72]),
        mapping=mapping,
    )
    clip = load_clip(prefix)
    assert clip.issues == ()
    symbols = clip.symbols(1, step_frames=1)
    assert symbols[9] == WANDER
    assert symbols[10] == symbols[39] == "open"
    assert symbols[40] == symbols[44] == "load"
    assert symbols[45] == symbols[59] == "close"
    assert symbols[60] == symbols[100] == "open"
    assert symbols[101] == WANDER
    # with 15-frame steps the step overlapping a later start switches at once
    assert runs(clip.symbols(1, step_frames=15)) == [
        (0, 1, "open"),
        (2, 2, "load"),
        (3, 3, "close"),
        (4, 6, "open"),
        (7, 7, WANDER),
    ]
    assert clip.symbols(2) == {4: "getin"}
    assert clip.symbol_in(1, 45, 46) == ("close", 1)
    assert clip.activity_labels() == {1: COLLECTION, 2: OTHER}


def test_activity_labels():
    objects = [ObjectRecord(i, 1, 0, (0, 0, 1, 1), ObjectType.PERSON) for i in range(4)]
    objects.append(ObjectRecord(9, 1, 0, (0, 0, 1, 1), ObjectType.CAR))
    mapping = [
        MappingRecord(0, EventType.UNLOADING, 1, 0, 0, (0, 1, 9)),
        MappingRecord(1, EventType.LOADING, 1, 0, 0, (1, 2, 9)),
        MappingRecord(2, EventType.RUNNING, 1, 0, 0, (3,)),
    ]
    clip = Clip.from_records(objects, mapping=mapping)
    assert clip.issues == ()
    assert clip.activity_labels() == {0: DELIVERY, 1: DELIVERY, 2: COLLECTION, 3: OTHER}
    assert clip.activity_of(9) == DELIVERY  # any object, not only persons
    assert clip.involved_persons() == {0: (0, 1), 1: (1, 2), 2: (3,)}


def test_step_grouping_edge_cases():
    frames = [0, 14, 15, 29, 31, 60]  # step 0 twice, step 1 at both edges, step 2, none in 3, 4
    objects = [ObjectRecord(5, 6, f, (f, 0, 1, 1), ObjectType.PERSON) for f in reversed(frames)] + [
        ObjectRecord(6, 1, 61, (0, 0, 2, 2), ObjectType.OBJECT)
    ]
    mapping = [
        MappingRecord(0, EventType.OPEN_TRUNK, 1, 15, 15, (5,)),  # one frame, first of step 1
        MappingRecord(1, EventType.CLOSE_TRUNK, 1, 44, 44, (5,)),  # last frame of step 2
        MappingRecord(2, EventType.GET_INTO_VEHICLE, 1, 45, 90, (5,)),  # from the first of step 3
    ]
    clip = Clip.from_records(objects, mapping=mapping, name="edges")
    steps = clip.steps(15)
    assert [(s.step, s.frame_start, s.frame_end) for s in steps] == [
        (0, 0, 15),
        (1, 15, 30),
        (2, 30, 45),
        (3, 45, 60),
        (4, 60, 75),
        (5, 75, 90),
        (6, 90, 105),
    ]
    seen = {s.step: s.tracks for s in steps}
    assert [(t.frame, t.bbox_xywh_px, t.symbol) for t in seen[0]] == [(14, (14, 0, 1, 1), WANDER)]
    assert [(t.frame, t.symbol) for t in seen[1]] == [(29, "open")]
    assert [(t.frame, t.symbol) for t in seen[2]] == [(31, "close")]
    assert seen[3] == ()
    assert [(t.frame, t.symbol, t.event_id) for t in seen[4]] == [(60, "getin", 2)]
    assert seen[5] == seen[6] == ()
    assert clip.person_tracks()[5].steps_present(15) == frozenset({0, 1, 2, 4})
    assert clip.person_tracks()[5].steps_present(1) == frozenset(frames)
    assert clip.steps_present(30) == {5: frozenset({0, 1, 2})}
    # n_frames bounds the steps: 61 frames -> steps 0..4; 0 frames -> none
    assert [s.step for s in clip.step_records(15, n_frames=61)] == [0, 1, 2, 3, 4]
    assert list(clip.step_records(15, n_frames=0)) == []
    assert len(clip.steps(1)) == clip.n_frames == 91
    assert Clip("empty", ()).steps() == ()
    with pytest.raises(ValueError, match="step_frames"):
        clip.steps(0)
    with pytest.raises(ValueError, match="n_frames"):
        clip.steps(15, n_frames=-1)


def test_records_are_checked_and_normalised():
    record = ObjectRecord(np.int64(3), 1, np.int32(4), np.array([1, 2, 3, 4]), 1)
    assert record == ObjectRecord(3, 1, 4, (1, 2, 3, 4), ObjectType.PERSON)
    assert type(record.object_id) is int and record.object_type is ObjectType.PERSON
    with pytest.raises(ValueError, match="width"):
        ObjectRecord(1, 1, 0, (0, 0, -1, 1), 1)
    with pytest.raises(ValueError, match="unknown object type 0"):
        ObjectRecord(1, 1, 0, (0, 0, 1, 1), 0)
    with pytest.raises(ValueError, match="integer"):
        ObjectRecord(1.0, 1, 0, (0, 0, 1, 1), 1)
    with pytest.raises(ValueError, match="bbox"):
        ObjectRecord(1, 1, 0, (0, 0, 1), 1)
    with pytest.raises(ValueError, match="outside the event"):
        EventRecord(0, 1, 3, 10, 12, 13, (0, 0, 1, 1))
    assert MappingRecord(0, 2, 1, 0, 0, [3, 1, 3]).object_ids == (1, 3)
    with pytest.raises(ValueError, match="object_ids"):
        MappingRecord(0, 2, 1, 0, 0, "13")
    with pytest.raises(ValueError, match="more than 2 flags"):
        MappingRecord(0, 2, 1, 0, 0, (2,)).flags(2)
    assert set(EVENT_SYMBOLS.values()) | {WANDER} == set(TERMINALS)


def test_from_records_drops_duplicates():
    objects = [
        ObjectRecord(1, 2, 0, (0, 0, 1, 1), 1),
        ObjectRecord(1, 2, 0, (5, 5, 1, 1), 1),
        ObjectRecord(1, 2, 1, (0, 0, 1, 1), 2),
    ]
    clip = Clip.from_records(objects)
    assert clip.objects == (objects[0],)
    assert [(i.path, i.line) for i in clip.issues] == [("<objects>", None)] * 2
    # a Clip built directly still yields clean tracks (first box wins)
    raw = Clip("raw", tuple(objects))
    assert raw.person_tracks()[1].box_at(0) == (0, 0, 1, 1) and len(raw.person_tracks()[1]) == 1

