"""ActivityBelief: bad grammars, priors, confusion matrices and beam settings are refused
with a message naming them."""

from __future__ import annotations

import numpy as np
import pytest
from belief_helpers import (
    ALPHABET,
    CONFUSION,
    G_AB,
    G_BA,
    GRAMMARS,
    OBS,
)

from stare.belief import ActivityBelief, BeliefError, entropy_bits
from stare.grammar.model import Grammar
from stare.parsing.earley import EarleyParser


def test_duplicate_grammar_names():
    with pytest.raises(BeliefError, match="two grammars are named 'ab'"):
        ActivityBelief([G_AB, Grammar("ab", G_BA.rules)], ALPHABET)


def test_no_grammars():
    with pytest.raises(BeliefError, match="at least one"):
        ActivityBelief([], ALPHABET)


@pytest.mark.parametrize("priors, message", [
    ({"ab": 0.5, "ba": 0.3, "cyc": 0.1, "zzz": 0.1}, "unknown grammar 'zzz'"),
    ({"ab": 0.5, "ba": 0.5}, "no prior for grammar 'cyc'"),
    ({"ab": 0.5, "ba": 0.5, "cyc": 0.0}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.7, "cyc": -0.2}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.3, "cyc": float("nan")}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.3, "cyc": 0.3}, "sum to 1.1, not 1"),
    ({"ab": 0.5, "ba": 0.3, "cyc": "x"}, "prior of 'cyc' is not a number"),
])
def test_bad_priors(priors, message):
    with pytest.raises(BeliefError, match=message.replace("(", r"\(")):
        ActivityBelief(GRAMMARS, ALPHABET, priors=priors)


def test_priors_within_tolerance_are_renormalised():
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2000005})
    assert belief.prior.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("confusion, message", [
    (np.eye(2), "must be 3x3"),
    (np.eye(3) * 0.9, "column 'a' of the confusion matrix sums to 0.9"),
    (CONFUSION.T, "column 'b' of the confusion matrix sums to 1.1"),
    (np.array([[1.2, 0, 0], [-0.2, 1, 0], [0, 0, 1]]), "non-negative"),
    (np.full((3, 3), np.nan), "finite"),
])
def test_bad_confusion(confusion, message):
    with pytest.raises(BeliefError, match=message):
        ActivityBelief(GRAMMARS, ALPHABET, confusion=confusion)


@pytest.mark.parametrize("kwargs", [{"prune": -0.1}, {"prune": 1.0}, {"prune": float("nan")},
                                    {"prune": "x"}, {"max_states": 2.5},
                                    {"max_states": 0}, {"group_prune": 1.0},
                                    {"group_prune": "x"}, {"merge_origins": "yes"},
                                    {"merge_origins": 1}])
def test_bad_beam(kwargs):
    with pytest.raises(BeliefError):
        ActivityBelief(GRAMMARS, ALPHABET, **kwargs)


def test_group_prune_reaches_every_parser():
    """The belief's group_prune is its parsers' beam: the same prefix likelihoods as a
    parser built with it."""
    belief = ActivityBelief(GRAMMARS, ALPHABET, group_prune=1e-3)
    alone = EarleyParser(belief.parsers[0].compiled, group_prune=1e-3)
    assert all(p.group_prune == 1e-3 for p in belief.parsers)
    for row in OBS[:20]:
        belief.step(row)
        alone.step(row)
    assert belief.parsers[0].prefix_log_likelihood == alone.prefix_log_likelihood


def test_merge_origins_reaches_every_parser():
    """Merging is off unless asked for; asked for, every parser merges, with the numbers
    of a parser built with it."""
    assert not any(p.merge_origins for p in ActivityBelief(GRAMMARS, ALPHABET).parsers)
    belief = ActivityBelief(GRAMMARS, ALPHABET, merge_origins=True)
    alone = EarleyParser(belief.parsers[0].compiled, merge_origins=True)
    assert all(p.merge_origins for p in belief.parsers)
    for row in OBS[:20]:
        belief.step(row)
        alone.step(row)
    assert belief.parsers[0].prefix_log_likelihood == alone.prefix_log_likelihood


def test_entropy_bits():
    assert entropy_bits(np.array([0.5, 0.5])) == 1.0
    assert entropy_bits(np.array([1.0, 0.0])) == 0.0
    assert entropy_bits(np.full(8, 1 / 8)) == pytest.approx(3.0)


def test_numpy_beam_values_are_accepted():
    belief = ActivityBelief(GRAMMARS, ALPHABET, prune=np.float32(1e-6), max_states=np.int64(40))
    assert belief.step(OBS[0]).posterior.sum() == pytest.approx(1.0)
