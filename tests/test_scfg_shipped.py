"""The shipped VIRAT grammars (pipelines/virat) load cleanly and keep the thesis structure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.grammar.model import SKIP, expectation_matrix, spectral_radius, termination_probabilities
from stare.grammar.reader import load_grammar

GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars"
THESIS_GRAMMARS = GRAMMARS.parent / "grammars-thesis"
VIRAT_TERMINALS = {"getout", "open", "unload", "load", "close", "getin", "wander"}


# ------------------------------------------------------- shipped grammars


_TRUNK = {"getout", "open", "close", "getin", "wander"}


@pytest.mark.parametrize(
    ("directory", "stem", "terminals"),
    [
        (GRAMMARS, "collection", _TRUNK | {"load"}),
        (GRAMMARS, "delivery", _TRUNK | {"unload"}),
        (GRAMMARS, "other", _TRUNK),  # people who help at a trunk are `other`
        (THESIS_GRAMMARS, "collection", _TRUNK | {"load"}),
        (THESIS_GRAMMARS, "delivery", _TRUNK | {"unload"}),
        (THESIS_GRAMMARS, "other", {"getout", "getin", "wander"}),
    ],
)
def test_shipped_grammars_load_cleanly(directory, stem, terminals):
    grammar = load_grammar(directory / f"{stem}.scfg")  # warnings are errors in this suite
    assert grammar.name == stem
    assert set(grammar.terminals) <= VIRAT_TERMINALS
    assert set(grammar.terminals) == terminals
    assert grammar.uses_skip
    radius = spectral_radius(expectation_matrix(grammar))
    if directory == THESIS_GRAMMARS:  # X -> X X [0.5] | ...: critical, still consistent
        assert radius == pytest.approx(1.0, abs=1e-12)
    else:  # geometric blocks: each block continues with probability 0.85 or 0.9
        assert radius == pytest.approx(0.9, abs=1e-9)
    assert np.all(termination_probabilities(grammar) == 1.0)
    for lhs in grammar.nonterminals:
        assert sum(r.prob for r in grammar.rules_for(lhs)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("stem", "action"), [("collection", "LOAD"), ("delivery", "UNLOAD")])
def test_shipped_activity_grammars_keep_the_thesis_core(stem, action):
    grammar = load_grammar(GRAMMARS / f"{stem}.scfg")
    assert [(r.rhs, r.prob) for r in grammar.rules_for("CORE")] == [
        (("BEFORE", action, "AFTER"), 0.5),
        (("BEFORE", action), 0.25),
        ((action, "AFTER"), 0.25),
    ]
    assert sorted((r.rhs, r.prob) for r in grammar.rules_for("S")) == sorted([
        (("CORE",), 0.70), (("WANDER", "CORE"), 0.15), (("CORE", "WANDER"), 0.10),
        (("WANDER", "CORE", "WANDER"), 0.05)])
    assert [(r.rhs, r.prob) for r in grammar.rules_for(action)] == [
        ((action.lower(), action), 0.765),
        (("SKIP", action), 0.085),
        ((action.lower(),), 0.135),
        (("SKIP",), 0.015),
    ]


@pytest.mark.parametrize(("stem", "action"), [("collection", "LOAD"), ("delivery", "UNLOAD")])
def test_thesis_grammars_keep_the_thesis_structure(stem, action):
    grammar = load_grammar(THESIS_GRAMMARS / f"{stem}.scfg")
    assert [(r.rhs, r.prob) for r in grammar.rules_for("S")] == [
        (("BEFORE", action, "AFTER"), 0.5),
        (("BEFORE", action), 0.25),
        ((action, "AFTER"), 0.25),
    ]
    assert [(r.rhs, r.prob) for r in grammar.rules_for(action)] == [
        ((action, action), 0.5),
        ((action.lower(),), 0.4),
        ((SKIP,), 0.1),
    ]

