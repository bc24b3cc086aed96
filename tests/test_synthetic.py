"""The synthetic VIRAT-style annotation set: it round-trips and keeps >= 6 people busy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.belief import ActivityBelief
from stare.grammar.reader import load_grammar
from stare.synth.annotations import make_annotation_set, make_clip, sample_actions
from stare.virat import ACTIVITIES, EVENT_SYMBOLS, TERMINALS, WANDER, ObjectType, load_clip

GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars"


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    return make_annotation_set(out, 2, people_at_once=6, seconds=40, fps=30, seed=5)


def test_files_read_back_with_labels_and_no_issues(generated):
    for made in generated:
        clip = load_clip(made.prefix, require_events=True)
        assert clip.issues == ()
        assert clip.n_frames == made.n_frames == 1200
        assert clip.activity_labels() == {p.track_id: p.activity for p in made.people}
        cars = clip.tracks(ObjectType.CAR)
        assert sorted(cars) == list(made.car_ids)
        # Every action event involves its person and the person's car.
        involved = clip.involved_persons()
        for span in clip.event_spans():
            (person,) = involved[span.event_id]
            car = next(p.car_id for p in made.people if p.track_id == person)
            assert set(span.object_ids) == {person, car}
            assert span.symbol in EVENT_SYMBOLS.values()


def _expected_symbol(person, start, end):
    """The symbol virat assigns over frames [start, end): the most recently started action
    segment overlapping the range, else wander."""
    best = None
    for seg in person.segments:
        if seg.symbol != WANDER and seg.start_frame < end and seg.end_frame > start:
            if best is None or seg.start_frame > best.start_frame:
                best = seg
    return WANDER if best is None else best.symbol


def test_symbols_per_frame_and_per_step(generated):
    made = generated[0]
    clip = load_clip(made.prefix)
    for person in made.people:
        for frame in range(person.first_frame, person.end_frame, 7):
            assert clip.symbol_in(person.track_id, frame, frame + 1)[0] == person.symbol_at(frame)
        for step, symbol in clip.symbols(person.track_id, 15).items():
            assert symbol == _expected_symbol(person, step * 15, step * 15 + 15)


def test_at_least_six_people_at_once_in_every_step(generated):
    for made in generated:
        clip = load_clip(made.prefix)
        counts = [len(r.tracks) for r in clip.step_records(15)]
        assert min(counts) >= 6
        assert all(made.people_at(f) >= 6 for f in range(0, made.n_frames, 29))


def test_segments_tile_each_person_and_last_a_few_steps(generated):
    for made in generated:
        for person in made.people:
            segs = person.segments
            assert all(a.end_frame == b.start_frame for a, b in zip(segs, segs[1:], strict=False))
            assert all(s.n_frames >= 30 for s in segs)  # min_segment_seconds = 1 s
            assert all(a.symbol != b.symbol for a, b in zip(segs, segs[1:], strict=False))


def test_deterministic_for_a_seed(tmp_path):
    a = make_clip(tmp_path / "A", seconds=20, seed=3)
    b = make_clip(tmp_path / "B", seconds=20, seed=3)
    c = make_clip(tmp_path / "C", seconds=20, seed=4)
    for name in ("objects", "events", "mapping"):
        assert getattr(a.files, name).read_bytes() == getattr(b.files, name).read_bytes()
    assert a.people == b.people
    assert a.people != c.people


def test_action_sequences_are_sentences_of_their_grammar():
    grammars = [load_grammar(GRAMMARS / f"{n}.scfg") for n in ACTIVITIES]
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(60):
        activity = ACTIVITIES[int(rng.integers(3))]
        actions = sample_actions(activity, rng)
        seen.add((activity, actions))
        belief = ActivityBelief(grammars, TERMINALS)
        for symbol in actions:
            for _ in range(2):  # two steps per action
                belief.step(np.eye(len(TERMINALS))[TERMINALS.index(symbol)])
        final = belief.final(viterbi=False)
        assert np.isfinite(final["sentence_log_likelihood"][activity]), actions
        if activity != "other":
            core = "unload" if activity == "delivery" else "load"
            assert actions.count(core) == 1
    assert len(seen) > 15


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"people_at_once": 0}, "people_at_once must be a positive integer"),
        ({"seconds": -1}, "seconds must be a positive number"),
        ({"activity_weights": {"dancing": 1.0}}, "unknown activity 'dancing'"),
        ({"action_seconds": (3, 1)}, "action_seconds must satisfy"),
        ({"wander_probability": 2}, "wander_probability"),
        ({"seconds": 0.5}, "shorter than one segment"),
        ({"loiter_probability": 1.5}, "loiter_probability must be in"),
        ({"loiter_seconds": (0, 10)}, "loiter_seconds must satisfy"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_clip(tmp_path / "X", **kwargs)


def test_activity_weights(tmp_path):
    made = make_clip(tmp_path / "D", seconds=30, seed=1, activity_weights={"delivery": 1.0})
    # Only delivery people, except a slot's last person shrunk to a wander when nothing
    # else fits.
    for car in made.car_ids:
        people = [p for p in made.people if p.car_id == car]
        assert {p.activity for p in people[:-1]} == {"delivery"}
        assert people[-1].activity == "delivery" or people[-1].actions == (WANDER,)


def test_loitering_gives_heavy_tailed_wanders_and_leaves_the_default_clips_alone(tmp_path):
    from stare.grammar.durations import run_lengths
    from stare.virat import load_clip

    plain = make_clip(tmp_path / "P", people_at_once=4, seconds=240, seed=8)
    again = make_clip(tmp_path / "Q", people_at_once=4, seconds=240, seed=8,
                      loiter_probability=0.0)
    assert plain.files.objects.read_bytes() == again.files.objects.read_bytes()
    loiter = make_clip(tmp_path / "L", people_at_once=4, seconds=240, seed=8,
                       loiter_probability=0.5)
    short = run_lengths([load_clip(plain.prefix)])[WANDER]
    long = run_lengths([load_clip(loiter.prefix)])[WANDER]
    assert max(short) <= 17 and max(long) > 40  # 2-8 s wanders; loiters of 20 s and more
