"""The real VIRAT sample clip (VIRAT_S_000004): objects, events, labels and steps."""

from pathlib import Path

import pytest
from virat_helpers import runs

from stare.virat import (
    DELIVERY,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    OTHER,
    TERMINALS,
    WANDER,
    Clip,
    EventType,
    ObjectType,
    StepRecord,
    list_clips,
    load_clip,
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

