"""The thesis's MI estimate (stare.belief.thesis) and the mmia-thesis policy, on grammars
small enough to work out by hand."""

from __future__ import annotations

import math

import pytest

from stare.attention.policies import KNOWN_POLICIES, POLICIES, Candidate, make_policy
from stare.belief import ActivityBelief
from stare.belief.thesis import thesis_expected_entropy, with_information
from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser


def h(*p):
    return -sum(x * math.log2(x) for x in p if x > 0)


def test_one_hypothesis_per_grammar_agrees_with_the_exact_mi():
    """After 'a', x predicts b 0.6 / c 0.4 and y b 0.2 / c 0.8, one derivation each: the
    maximum forward probability is the prefix probability, so with an identity detector
    H'_thesis = 0.4 H(3/4) + 0.6 H(1/3), the exact E[H']."""
    x = parse_grammar("S -> a b [0.6] | a c [0.4]", "x")
    y = parse_grammar("S -> a b [0.2] | a c [0.8]", "y")
    belief = ActivityBelief([x, y], ["a", "b", "c"], prune=0.0)
    state = belief.step([1.0, 0.0, 0.0])
    expected = 0.4 * h(0.75, 0.25) + 0.6 * h(1 / 3, 2 / 3)
    assert thesis_expected_entropy(belief) == pytest.approx(expected)
    assert state.expected_entropy_bits == pytest.approx(expected)
    thesis = with_information(belief, state, "thesis")
    assert thesis.mutual_information_bits == pytest.approx(1.0 - expected)
    assert with_information(belief, state, "exact") is state


def test_the_best_hypothesis_stands_for_the_sum():
    """Both grammars read 'a b' for sure, so the exact MI of that look is 0; but x then has
    two hypotheses of forward 0.5 each (A -> b . c, A -> b . d) and y one of 1, so the
    thesis's posterior after the simulated b is (1/3, 2/3): MI_thesis = 1 - H(1/3)."""
    x = parse_grammar("S -> a A [1.0]\nA -> b c [0.5] | b d [0.5]", "x")
    y = parse_grammar("S -> a b e [1.0]", "y")
    alphabet = ["a", "b", "c", "d", "e"]
    belief = ActivityBelief([x, y], alphabet, prune=0.0)
    state = belief.step([1.0, 0.0, 0.0, 0.0, 0.0])
    assert state.mutual_information_bits == pytest.approx(0.0, abs=1e-12)
    assert thesis_expected_entropy(belief) == pytest.approx(h(1 / 3, 2 / 3))
    parser = EarleyParser(x, alphabet, prune=0.0)
    parser.step([1, 0, 0, 0, 0])
    parser.step([0, 1, 0, 0, 0])
    assert math.exp(parser.max_forward_log_probability) == pytest.approx(0.5)
    assert math.exp(parser.prefix_log_likelihood) == pytest.approx(1.0)


def test_mmia_thesis_is_registered_beside_the_default_five_and_ranks_by_h_minus_h():
    assert "mmia-thesis" in KNOWN_POLICIES and "mmia-thesis" not in POLICIES
    policy = make_policy("mmia-thesis")
    assert policy.information == "thesis" and make_policy("mmia").information == "exact"
    # Track 2's look is expected to confuse it less than track 1's (MI fields both 0).
    choice = policy.select([Candidate(1, 0.5, 0.9, 0.0), Candidate(2, 0.5, 0.6, 0.0)], 1)
    assert choice.chosen_ids == (2,) and choice.reason == "max-mi-thesis"


def test_parser_handler_publishes_the_thesis_estimate_when_asked():
    from stare.loop.parser import ParserHandler
    from stare.schemas.messages import ActivityBelief as BeliefMessage
    from stare.schemas.messages import StepTracks, TrackBox

    x = parse_grammar("S -> a A [1.0]\nA -> b c [0.5] | b d [0.5]", "x")
    y = parse_grammar("S -> a b e [1.0]", "y")
    alphabet = ["a", "b", "c", "d", "e"]
    published = {}
    for information in ("exact", "thesis"):
        handler = ParserHandler([x, y], alphabet, "cam", prune=0.0, information=information)
        handler.on_tracks(StepTracks(camera_id="cam", step=0, t_ns=0, frame_start=0,
                                     frame_end=1, tracks=[TrackBox(
                                         track_id=1, bbox_xywh_px=(0.0, 0.0, 1.0, 1.0))]))
        beliefs = [m for m in handler.finish_step(0) if isinstance(m, BeliefMessage)]
        published[information] = beliefs[0].expected_entropy_bits
    # After a missing first step the next symbol is b in both grammars (see above).
    assert published["exact"] == pytest.approx(1.0)
    assert published["thesis"] == pytest.approx(h(1 / 3, 2 / 3))
    with pytest.raises(ValueError, match="information must be one of"):
        ParserHandler([x, y], alphabet, "cam", information="max")
