"""VIRAT annotation reading, checking, writing and per-step ground truth."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.virat import (
    COLLECTION,
    DELIVERY,
    EVENT_SYMBOLS,
    EVENTS_SUFFIX,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    OTHER,
    TERMINALS,
    WANDER,
    AnnotationFileNotFoundError,
    AnnotationIssue,
    Clip,
    EventRecord,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    StepRecord,
    clip_files,
    format_mapping,
    list_clips,
    load_clip,
    parse_events,
    parse_mapping,
    parse_objects,
    read_events,
    read_mapping,
    read_objects,
    write_clip,
)

SAMPLE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "virat"
SAMPLE = SAMPLE_DIR / "VIRAT_S_000004"


@pytest.fixture(scope="module")
def sample() -> Clip:
    if not Path(str(SAMPLE) + OBJECTS_SUFFIX).exists():
        pytest.skip(
            f"VIRAT sample not available at {SAMPLE_DIR.resolve()} (only in the shared tree)"
        )
    return load_clip(SAMPLE)


def write(tmp: Path, name: str, *, objects=None, events=None, mapping=None) -> Path:
    """Write hand-made annotation texts (None: no file) and return the clip prefix."""
    prefix = tmp / name
    for text, suffix in (
        (objects, OBJECTS_SUFFIX),
        (events, EVENTS_SUFFIX),
        (mapping, MAPPING_SUFFIX),
    ):
        if text is not None:
            Path(str(prefix) + suffix).write_bytes(text.encode() if isinstance(text, str) else text)
    return prefix


def person_rows(object_id: int, frames, object_type: int = 1) -> str:
    frames = list(frames)
    return "".join(f"{object_id} {len(frames)} {f} {f} 20 30 40 {object_type}\n" for f in frames)


def mapping_line(event_id, event_type, start, end, ids, n_flags=6) -> str:
    flags = " ".join("1" if i in ids else "0" for i in range(n_flags))
    return f"{event_id} {event_type} {end - start + 1} {start} {end} {len(ids)} {flags}\n"


# --------------------------------------------------------------------------- the shared sample


def test_sample_objects(sample):
    assert sample.name == "VIRAT_S_000004"
    assert sample.issues == ()
    assert len(sample.objects) == 24797
    tracks = sample.tracks()
    assert sorted(tracks) == [1, 2, 3, 5, 6, 7, 8, 9, 10]
    by_type = {t: sorted(i for i, tr in tracks.items() if tr.object_type == t) for t in ObjectType}
    assert by_type == {
        ObjectType.PERSON: [1, 3, 7, 8],
        ObjectType.CAR: [2, 6],
        ObjectType.VEHICLE: [],
        ObjectType.OBJECT: [5, 9, 10],
        ObjectType.BIKE: [],
    }
    persons = sample.person_tracks()
    spans = {i: (t.first_frame, t.last_frame, len(t)) for i, t in persons.items()}
    assert spans == {
        1: (1931, 8689, 6759),
        3: (7085, 8041, 957),
        7: (11219, 16123, 4905),
        8: (14557, 16477, 1921),
    }
    first = persons[1]
    assert first.box_at(1931) == (0, 709, 65, 139)
    assert first.box_at(1930) is None
    assert first.boxes.shape == (6759, 4) and not first.frames.flags.writeable
    assert sample.n_frames == 16773


def test_sample_events_and_mapping(sample):
    assert len(sample.events) == 894
    assert len(sample.mapping) == 9
    spans = sample.event_spans()
    assert [s.event_id for s in spans] == [0, 1, 2, 3, 4, 5, 6, 8, 9]
    counts = {t: sum(s.event_type == t for s in spans) for t in EventType if t <= 6}
    assert counts == {
        EventType.LOADING: 0,
        EventType.UNLOADING: 1,
        EventType.OPEN_TRUNK: 2,
        EventType.CLOSE_TRUNK: 2,
        EventType.GET_INTO_VEHICLE: 2,
        EventType.GET_OUT_OF_VEHICLE: 2,
    }
    assert all(s.event_type <= 6 for s in spans)
    # flag i is object id i: the unloading involves person 1, car 2 and object 5
    unload = next(s for s in spans if s.event_type == EventType.UNLOADING)
    assert (unload.event_id, unload.start_frame, unload.end_frame) == (2, 7546, 7675)
    assert unload.object_ids == (1, 2, 5)
    assert sample.involved_persons() == {
        0: (3,),
        1: (3,),
        2: (1,),
        3: (3,),
        4: (3,),
        5: (7,),
        6: (7,),
        8: (7,),
        9: (7,),
    }
    # person 3 gets out of car 2, opens and closes its trunk and gets back in; same for 7 / 6
    assert [s.symbol for s in sample.events_of(3)] == ["getout", "open", "close", "getin"]
    assert [s.symbol for s in sample.events_of(7)] == ["getout", "open", "close", "getin"]
    assert {i for s in sample.events_of(2) for i in s.object_ids} == {1, 2, 3, 5}
    assert sample.events_of(8) == ()


def test_sample_labels(sample):
    assert sample.activity_labels() == {1: DELIVERY, 3: OTHER, 7: OTHER, 8: OTHER}


def runs(symbols: dict[int, str]) -> list[tuple[int, int, str]]:
    """Collapse {step: symbol} into (first step, last step, symbol) runs."""
    out: list[list] = []
    for step, symbol in sorted(symbols.items()):
        if out and out[-1][2] == symbol and out[-1][1] == step - 1:
            out[-1][1] = step
        else:
            out.append([step, step, symbol])
    return [tuple(r) for r in out]


def test_sample_symbols_per_step(sample):
    # person 3 is visible in frames 7085..8041, i.e. steps 472..536 of 15 frames
    assert runs(sample.symbols(3)) == [
        (472, 477, "getout"),  # event 0: frames 7030..7159
        (478, 492, WANDER),
        (493, 496, "open"),  # event 1: 7395..7453
        (497, 503, WANDER),
        (504, 508, "close"),  # event 3: 7573..7631
        (509, 527, WANDER),
        (528, 536, "getin"),  # event 4: 7934..8077, beyond the last box
    ]
    assert runs(sample.symbols(1)) == [(128, 502, WANDER), (503, 511, "unload"), (512, 579, WANDER)]
    assert set(sample.symbols(8).values()) == {WANDER}
    assert sample.steps_present()[3] == frozenset(range(472, 537))


def test_sample_step_records(sample):
    steps = sample.steps()
    assert len(steps) == -(-16773 // 15) == 1119
    assert [s.step for s in steps] == list(range(1119))
    assert steps[0] == StepRecord(0, 0, 15, ())
    step = steps[505]
    assert (step.frame_start, step.frame_end) == (7575, 7590)
    truth = step.by_track()
    assert sorted(truth) == [1, 3]
    assert truth[3].symbol == "close" and truth[3].event_id == 3 and truth[3].frame == 7589
    assert truth[3].bbox_xywh_px == sample.person_tracks()[3].box_at(7589)
    assert truth[1].symbol == "unload" and truth[1].activity == DELIVERY
    visible = {}
    for s in steps:
        for t in s.tracks:
            visible.setdefault(t.track_id, set()).add(s.step)
            assert t.symbol in TERMINALS
    assert visible == {i: set(v) for i, v in sample.steps_present().items()}


def test_sample_round_trip(sample, tmp_path):
    files = sample.write(tmp_path / "copy")
    again = load_clip(files.prefix)
    assert again.objects == sample.objects
    assert again.events == sample.events
    assert again.mapping == sample.mapping
    assert again.issues == ()
    # the mapping keeps one flag per object id 0..10, as in the release
    line = Path(files.mapping).read_text().splitlines()[0]
    assert line.split() == "0 6 130 7030 7159 2 0 0 1 1 0 0 0 0 0 0 0".split()


def test_sample_locations(sample):
    assert list_clips(SAMPLE_DIR) == [SAMPLE]
    from_dir = load_clip(SAMPLE_DIR)
    from_file = load_clip(str(SAMPLE) + MAPPING_SUFFIX)
    assert from_dir.objects == from_file.objects == sample.objects
    assert from_dir.files.prefix == SAMPLE


# --------------------------------------------------------------------------- readers


def test_malformed_object_lines_are_reported_and_skipped(tmp_path):
    path = tmp_path / ("c" + OBJECTS_SUFFIX)
    path.write_text(
        "1 2 0 10 20 30 40 1\n"  # 1 ok
        "1 2 1 10 20 30 1\n"  # 2 seven fields
        "1 2 x 10 20 30 40 1\n"  # 3 not an integer
        "1 2 2 10 20 -30 40 1\n"  # 4 negative width
        "1 2 3 10 20 30 40 7\n"  # 5 unknown type
        "1 2 4 10 20 30.5 40 1\n"  # 6 float
        "2 1 4 -5 -6 30 40 2\n"  # 7 ok: boxes may leave the image
        "1 2 0 11 21 31 41 1\n"  # 8 repeats object 1 frame 0
        "2 1 5 1 1 1 1 4\n"  # 9 changes the type of object 2
        "3 1 9 1 1 1 99999999999 1\n"  # 10 out of range
        "1 2 1 10 20 30 40 1 extra\n"  # 11 nine fields
        "-1 2 1 10 20 30 40 1\n"  # 12 negative id
    )
    records, issues = read_objects(path)
    assert records == [
        ObjectRecord(1, 2, 0, (10, 20, 30, 40), ObjectType.PERSON),
        ObjectRecord(2, 1, 4, (-5, -6, 30, 40), ObjectType.CAR),
    ]
    assert [i.line for i in issues] == [2, 3, 4, 5, 6, 8, 9, 10, 11, 12]
    assert all(i.path == str(path) and i.skipped for i in issues)
    messages = {i.line: i.message for i in issues}
    assert "expected 8 fields" in messages[2] and "got 7" in messages[2]
    assert "not an integer: 'x'" in messages[3]
    assert "width" in messages[4]
    assert "unknown object type 7" in messages[5]
    assert "not an integer: '30.5'" in messages[6]
    assert "repeats (line 1)" in messages[8]
    assert "type 4 here but type 2 (line 7)" in messages[9]
    assert "out of range" in messages[10]
    assert "object id" in messages[12]
    assert str(issues[0]).startswith(f"{path}:2: expected 8 fields")


def test_crlf_cr_blank_lines_tabs_and_bom():
    lf = "1 2 0 10 20 30 40 1\n1 2 1 10 20 30 40 1\n"
    variants = [
        lf.replace("\n", "\r\n"),
        lf.replace("\n", "\r"),
        "\n\n" + lf.replace("\n", " \r\n\r\n\t\n"),
        "\ufeff" + lf.replace(" ", "\t"),
        lf.replace(" ", "  ").rstrip("\n"),
    ]
    expected, no_issues = parse_objects(lf)
    assert no_issues == [] and len(expected) == 2
    for text in variants:
        assert parse_objects(text) == (expected, [])
    # line numbers count blank lines
    records, issues = parse_objects("\r\n\r\n1 2 0 10 20 30 40\r\n", "f")
    assert records == [] and [(i.path, i.line) for i in issues] == [("f", 3)]


def test_malformed_event_lines():
    text = (
        "0 6 10 100 109 100 1 2 3 4\n"  # 1 ok
        "0 6 10 100 109 101 1 2 3\n"  # 2 nine fields
        "0 6 10 100 109 110 1 2 3 4\n"  # 3 frame outside the event
        "1 13 10 100 109 100 1 2 3 4\n"  # 4 unknown event type
        "2 1 10 109 100 105 1 2 3 4\n"  # 5 end before start
        "0 5 10 100 109 102 1 2 3 4\n"  # 6 contradicts line 1
        "0 6 10 100 109 100 1 2 3 4\n"  # 7 repeats line 1
        "0 6 10 100 109 103 1 2 -3 4\n"  # 8 negative width
        "3 9 1 5 5 5 0 0 0 0\n"  # 9 ok (carrying, zero-size box)
    )
    records, issues = parse_events(text, "ev")
    assert [(r.event_id, r.frame) for r in records] == [(0, 100), (3, 5)]
    assert records[1].event_type == EventType.CARRYING
    assert [i.line for i in issues] == [2, 3, 4, 5, 6, 7, 8]
    messages = [i.message for i in issues]
    assert "expected 10 fields" in messages[0]
    assert "outside the event [100, 109]" in messages[1]
    assert "unknown event type 13" in messages[2]
    assert "before start" in messages[3]
    assert "contradicts" in messages[4] and "(line 1)" in messages[4]
    assert "repeats (line 1)" in messages[5]
    assert "width" in messages[6]


def test_malformed_mapping_lines():
    text = (
        "0 2 10 100 109 2 0 1 1\n"  # 1 ok
        "1 2 10 100 109 1 0 2 1\n"  # 2 flag 2
        "2 2 10 100 109\n"  # 3 five fields
        "3 1 10 100 109 3 1 1\n"  # 4 count disagrees with flags: kept, flags win
        "0 2 10 100 109 1 1\n"  # 5 repeats event 0
        "4 3 10 100 109 0\n"  # 6 ok, no object
        "5 3 10 a 109 0\n"  # 7 not an integer
    )
    records, issues = parse_mapping(text, "map")
    assert records == [
        MappingRecord(0, EventType.UNLOADING, 10, 100, 109, (1, 2)),
        MappingRecord(3, EventType.LOADING, 10, 100, 109, (0, 1)),
        MappingRecord(4, EventType.OPEN_TRUNK, 10, 100, 109, ()),
    ]
    assert [(i.line, i.skipped) for i in issues] == [
        (2, True),
        (3, True),
        (4, False),
        (5, True),
        (7, True),
    ]
    assert "flags must be 0 or 1, got 2" in issues[0].message
    assert "at least 6 fields" in issues[1].message
    assert "declares 3 objects but flags 2" in issues[2].message
    assert str(issues[2]).endswith("(kept)")
    assert "repeats (line 1)" in issues[3].message
    assert records[0].n_objects == 2 and records[0].flags(4) == (0, 1, 1, 0)


def test_missing_files(tmp_path):
    with pytest.raises(AnnotationFileNotFoundError) as caught:
        load_clip(tmp_path / "nothing")
    assert isinstance(caught.value, FileNotFoundError)
    assert "objects" in str(caught.value) and "nothing" + OBJECTS_SUFFIX in str(caught.value)
    assert caught.value.filename.endswith("nothing" + OBJECTS_SUFFIX)
    for reader, kind in (
        (read_objects, "objects"),
        (read_events, "events"),
        (read_mapping, "mapping"),
    ):
        with pytest.raises(FileNotFoundError, match=f"VIRAT {kind} annotation file not found"):
            reader(tmp_path / "absent.txt")
    with pytest.raises(AnnotationFileNotFoundError, match="objects"):
        load_clip(tmp_path)  # empty directory
    with pytest.raises(FileNotFoundError):
        list_clips(tmp_path / "no-such-dir")


def test_objects_only_clip_has_no_events(tmp_path):
    prefix = write(tmp_path, "solo", objects=person_rows(1, range(30)))
    clip = load_clip(prefix)
    assert clip.issues == () and clip.events == () and clip.mapping == ()
    assert clip.files.events is None and clip.files.mapping is None
    assert clip.activity_labels() == {1: OTHER}
    assert set(clip.symbols(1).values()) == {WANDER}
    with pytest.raises(AnnotationFileNotFoundError, match="events"):
        load_clip(prefix, require_events=True)


def test_events_without_mapping_are_reported(tmp_path):
    prefix = write(
        tmp_path,
        "nomap",
        objects=person_rows(1, range(30)),
        events="0 2 2 3 4 3 1 1 1 1\n0 2 2 3 4 4 1 1 1 1\n",
    )
    clip = load_clip(prefix)
    assert len(clip.events) == 2
    (issue,) = clip.issues
    assert issue.path.endswith(MAPPING_SUFFIX) and issue.line is None and not issue.skipped
    assert "1 events are not attributed" in issue.message
    assert clip.activity_labels() == {1: OTHER}
    # the event exists, but nobody is in it
    assert [(s.event_id, s.object_ids) for s in clip.event_spans()] == [(0, ())]


def test_cross_file_disagreements_are_noted(tmp_path):
    prefix = write(
        tmp_path,
        "cross",
        objects=person_rows(1, range(30)),
        events="0 2 2 3 4 3 1 1 1 1\n5 1 1 9 9 9 1 1 1 1\n",
        mapping=mapping_line(0, 2, 3, 6, {1, 4}) + mapping_line(7, 3, 1, 2, {1}),
    )
    clip = load_clip(prefix)
    assert all(not i.skipped for i in clip.issues)
    text = "\n".join(i.message for i in clip.issues)
    assert "event 0 involves object ids [4] that have no boxes" in text
    assert "event 5 has no mapping line" in text
    assert "event 7 has no boxes" in text
    assert "event 0 (type, start, end) is (2, 3, 6) here but (2, 3, 4)" in text
    # the mapping decides the interval: frames 3..6
    assert clip.symbols(1, step_frames=1) == {
        f: ("unload" if 3 <= f <= 6 else "open" if f in (1, 2) else WANDER) for f in range(30)
    }
    assert clip.activity_labels() == {1: DELIVERY}


def test_directory_with_several_clips(tmp_path):
    write(tmp_path, "b", objects=person_rows(1, [0]))
    write(tmp_path, "a", objects=person_rows(1, [0]))
    (tmp_path / ("x" + EVENTS_SUFFIX)).write_text("")
    assert list_clips(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    with pytest.raises(ValueError, match="holds 2 clips"):
        load_clip(tmp_path)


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


# --------------------------------------------------------------------------- robustness

token = st.one_of(
    st.integers(-3, 14).map(str),
    st.sampled_from(
        [
            "",
            " ",
            "\t",
            "\r",
            "\r\n",
            "\n",
            "x",
            "1.5",
            "-",
            "+7",
            "99999999999",
            "\x00",
            "\u0665",
            "1e3",
            "\ufeff",
        ]
    ),
)
near_valid = st.lists(st.lists(token, max_size=20).map(" ".join), max_size=12).map("\n".join)
garbage = st.one_of(near_valid, st.text(max_size=300), st.binary(max_size=300))


def as_bytes(value) -> bytes:
    return value if isinstance(value, bytes) else value.encode("utf-8", errors="surrogatepass")


@given(garbage, garbage, garbage)
def test_arbitrary_content_never_crashes(tmp_path_factory, objects, events, mapping):
    prefix = write(
        tmp_path_factory.mktemp("fuzz"),
        "clip",
        objects=as_bytes(objects),
        events=as_bytes(events),
        mapping=as_bytes(mapping),
    )
    for reader, suffix in (
        (read_objects, OBJECTS_SUFFIX),
        (read_events, EVENTS_SUFFIX),
        (read_mapping, MAPPING_SUFFIX),
    ):
        records, issues = reader(str(prefix) + suffix)
        assert all(isinstance(i, AnnotationIssue) and i.path.endswith(suffix) for i in issues)
        assert all(i.line is None or i.line >= 1 for i in issues)
    for parse, text in ((parse_objects, objects), (parse_events, events), (parse_mapping, mapping)):
        if isinstance(text, str):
            parse(text)
    clip = load_clip(prefix)
    for step in clip.steps(15, n_frames=min(clip.n_frames, 3000)):
        assert all(t.symbol in TERMINALS for t in step.tracks)
    clip.activity_labels()
    clip.event_spans()
