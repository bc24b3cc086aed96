"""VIRAT annotation readers: malformed lines, line endings, missing and several files."""


import pytest
from virat_helpers import mapping_line, person_rows, write

from stare.virat import (
    DELIVERY,
    EVENTS_SUFFIX,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    OTHER,
    WANDER,
    AnnotationFileNotFoundError,
    EventType,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    list_clips,
    load_clip,
    parse_events,
    parse_mapping,
    parse_objects,
    read_events,
    read_mapping,
    read_objects,
)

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

