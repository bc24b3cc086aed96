"""Fuzzing the file readers: grammars, observation CSVs and VIRAT annotations.

Every input either parses or raises the reader's documented error, with a message naming
where (``GrammarError`` ``source:line:column: ...``, ``ObservationError``
``source[:line]: ...``); the VIRAT readers never raise on content (bad lines become
`AnnotationIssue` objects naming file and line). Inputs: mutated real files (the VIRAT
grammars, recordings/example-delivery.csv, a synthetic clip), lines built from the
formats' own tokens, and random text; `fuzz_settings` sets how many (10,000 each in
`make fuzz`) and a per-input deadline. Memory is checked with tracemalloc on the largest
inputs (128 KB each).
"""

from __future__ import annotations

import tracemalloc
import warnings

import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_fuzz_codec import fuzz_settings
from zenoh_fixtures import ROOT

from stare.grammar.model import Grammar, GrammarError, GrammarWarning
from stare.grammar.reader import parse_grammar
from stare.parsing.observations import ObservationError, Observations, parse_observations
from stare.virat import Clip, parse_events, parse_mapping, parse_objects

GRAMMARS = sorted((ROOT / "pipelines" / "virat" / "grammars").glob("*.scfg"))
OBSERVATIONS = ROOT / "recordings" / "example-delivery.csv"
MAX_INPUT = 4096


def _edited(text: str, edits: list[tuple[int, int, str]]) -> str:
    """Apply (op, position, text) edits: 0 insert, 1 delete a run, 2 replace a run."""
    for op, pos, piece in edits:
        pos %= len(text) + 1
        if op == 0:
            text = text[:pos] + piece + text[pos:]
        elif op == 1:
            text = text[:pos] + text[pos + len(piece) + 1:]
        else:
            text = text[:pos] + piece + text[pos + len(piece):]
    return text[:MAX_INPUT]


def texts(seeds: list[str], tokens: list[str]) -> st.SearchStrategy[str]:
    """Mutated seed files, lines of format tokens, or random text (at most 4 KB)."""
    piece = st.sampled_from(tokens) | st.text(max_size=6)
    edits = st.lists(st.tuples(st.integers(0, 2), st.integers(0, MAX_INPUT), piece),
                     min_size=1, max_size=6)
    mutated = st.builds(_edited, st.sampled_from(seeds), edits)
    line = st.lists(st.sampled_from(tokens), max_size=12).map(" ".join)
    built = st.lists(line, max_size=30).map("\n".join)
    return mutated | built | st.text(max_size=400)


def _no_warnings_but(category: type[Warning], record: list) -> None:
    for w in record:
        assert issubclass(w.category, category), w


# --- grammars --------------------------------------------------------------------------

GRAMMAR_SEEDS = [p.read_text(encoding="utf-8") for p in GRAMMARS]
GRAMMAR_TOKENS = ["S", "A", "B", "LOAD", "SKIP", "NOISE", "load", "walk", "->", "|", "[0.5]",
                  "[1.0]", "[0.25]", "[]", "[", "]", "[1e400]", "[nan]", "[-0.5]", "#", "\t",
                  "\n", "\r", "\ufeff", "S -> A [1.0]", "A -> a [1.0]", "A -> A A [0.9]"]


def check_grammar(text: str) -> None:
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        try:
            grammar = parse_grammar(text, "fuzzed", "fuzzed.scfg")
        except GrammarError as exc:
            assert str(exc).startswith("fuzzed.scfg") and exc.message
        else:
            assert isinstance(grammar, Grammar) and grammar.rules
    _no_warnings_but(GrammarWarning, record)


@fuzz_settings()
@given(text=texts(GRAMMAR_SEEDS, GRAMMAR_TOKENS))
def test_fuzzed_grammars_parse_or_raise_grammar_error(text):
    check_grammar(text)


def test_every_seed_grammar_parses():
    for text in GRAMMAR_SEEDS:
        check_grammar(text)
        parse_grammar(text, "seed")


# --- observations ----------------------------------------------------------------------

OBS_SEED = OBSERVATIONS.read_text(encoding="utf-8")
OBS_TOKENS = ["getout", "open", "unload", "load", "close", "getin", "wander", ",", ",,,,,,",
              "0.5", "1e-3", "1e400", "-0.1", "inf", "nan", "0x10", "1_0", '"', "#", "\r\n",
              "\n", "\ufeff", " ", "GetOut", "0.1,0.2,0.3,0.4,0.5,0.6,0.7"]


def check_observations(text: str) -> None:
    try:
        obs = parse_observations(text, "fuzzed.csv")
    except ObservationError as exc:
        assert str(exc).startswith("fuzzed.csv") and exc.message
    else:
        assert isinstance(obs, Observations) and len(obs) == len(obs.lines) > 0
        assert obs.likelihoods.shape == (len(obs), len(obs.terminals))
        assert (obs.likelihoods >= 0).all()


@fuzz_settings()
@given(text=texts([OBS_SEED], OBS_TOKENS))
def test_fuzzed_observation_files_parse_or_raise_observation_error(text):
    check_observations(text)


@fuzz_settings()
@given(text=texts([OBS_SEED], OBS_TOKENS), alphabet=st.permutations(
    ["getout", "open", "unload", "load", "close", "getin", "wander"]))
def test_fuzzed_observations_against_an_alphabet(text, alphabet):
    try:
        obs = parse_observations(text, "fuzzed.csv", alphabet)
    except ObservationError as exc:
        assert str(exc).startswith("fuzzed.csv")
    else:
        assert obs.terminals == tuple(alphabet)


# --- VIRAT annotations -----------------------------------------------------------------


@pytest.fixture(scope="module")
def virat_seeds(tmp_path_factory) -> dict[str, str]:
    from stare.synth.annotations import make_clip

    clip = make_clip(tmp_path_factory.mktemp("virat") / "SEED", people_at_once=2,
                     seconds=4.0, seed=1)
    files = clip.files
    return {"objects": files.objects.read_text()[:MAX_INPUT],
            "events": files.events.read_text()[:MAX_INPUT],
            "mapping": files.mapping.read_text()[:MAX_INPUT]}


VIRAT_TOKENS = ["0", "1", "2", "5", "7", "15", "-1", "2147483647", "2147483648",
                "99999999999999999999", "1.5", "x", "\t", " ", "\r", "\n", "\r\n", "\ufeff",
                "1 15 0 10 10 20 40 1", "0 1 15 0 14 3 10 10 20 40", "0 1 15 0 14 2 1 1"]


def check_virat(objects: str, events: str, mapping: str) -> None:
    parsed = {"objects": parse_objects(objects, "o.txt"), "events": parse_events(events, "e.txt"),
              "mapping": parse_mapping(mapping, "m.txt")}
    issues = [i for p in parsed.values() for i in p.issues]
    for issue in issues:
        assert str(issue).startswith(("o.txt", "e.txt", "m.txt")), issue
    clip = Clip.from_records(parsed["objects"].records, parsed["events"].records,
                             parsed["mapping"].records, issues=issues)
    persons = clip.person_tracks()
    for track_id in list(persons)[:5]:
        assert clip.activity_of(track_id)
    # The steps of the first 600 frames: a clip's step list is as long as its last frame
    # number, so the cap keeps a fuzzed frame 2**31 - 1 from making this test slow.
    for record in clip.step_records(15, n_frames=min(clip.n_frames, 600)):
        assert all(t.track_id in persons for t in record.tracks)


@fuzz_settings()
@given(data=st.data())
def test_fuzzed_virat_files_read_with_issues_never_raise(virat_seeds, data):
    files = {name: data.draw(texts([seed], VIRAT_TOKENS), label=name)
             for name, seed in virat_seeds.items()}
    check_virat(files["objects"], files["events"], files["mapping"])


# --- the largest inputs: bounded time and memory -----------------------------------------

BIG = 1 << 17


def _peak(fn, *args) -> int:
    tracemalloc.start()
    try:
        fn(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("text", [
    "S -> " + "a " * (BIG // 2) + "[1.0]",
    ("S -> A [1.0]\n" + "A -> a [1.0]\n" * (BIG // 13)),
    "x" * BIG,
], ids=["one-long-rule", "many-duplicate-lines", "one-bad-word"])
def test_a_large_grammar_is_read_in_bounded_memory(text):
    assert _peak(check_grammar, text) < 200 * len(text)


@pytest.mark.parametrize("text", [
    "a,b\n" + "0.5,0.5\n" * (BIG // 8),
    "a,b\n" + "0.5,\n" * (BIG // 5),
    "a," * (BIG // 2),
], ids=["many-rows", "bad-second-row", "wide-header"])
def test_a_large_observation_file_is_read_in_bounded_memory(text):
    assert _peak(check_observations, text) < 200 * len(text)


def test_large_virat_files_are_read_in_bounded_memory(virat_seeds):
    objects = "1 15 0 10 10 20 40 1\n" * (BIG // 21)
    garbage = "x y z\n" * (BIG // 6)
    assert _peak(check_virat, objects, garbage, garbage) < 200 * (len(objects) + 2 * BIG)
