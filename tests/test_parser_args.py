"""The parser's argument checks: likelihood rows, prune, max_states and the alphabet."""

import math

import pytest
from parser_helpers import (
    GRAMMAR_DIR,
    ROOM,
    ROOM_ALPHABET,
    SS,
    VIRAT_ALPHABET,
    assert_same_state,
    snapshot,
)
from reference import g

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import GrammarError
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser


# --------------------------------------------------------------------- argument errors
@pytest.mark.parametrize("bad", [
    [0.5], [0.5, 0.5, 0.5], [[0.5, 0.5]], 0.5, [],
])
def test_wrong_vector_length(bad):
    parser = EarleyParser(g("S -> a 0.5", "S -> b 0.5"), ("a", "b"))
    with pytest.raises(ValueError, match="expected 2 likelihoods"):
        parser.step(bad)
    assert parser.n_steps == 0


@pytest.mark.parametrize("bad", [[-0.1, 0.5], [math.nan, 0.5], [math.inf, 0.5],
                                 [0.5, -math.inf]])
def test_bad_likelihood_values(bad):
    parser = EarleyParser(g("S -> a 0.5", "S -> b 0.5"), ("a", "b"))
    parser.step([1.0, 0.0])
    before = snapshot(parser)
    with pytest.raises(ValueError, match="finite and non-negative"):
        parser.step(bad)
    assert_same_state(snapshot(parser), before)  # a rejected row changes nothing
    assert parser._n_history == 1


@pytest.mark.parametrize("prune", [-1e-12, 1.0, 1.5, math.nan, math.inf, -math.inf])
def test_bad_prune(prune):
    with pytest.raises(ValueError, match="prune must be in"):
        EarleyParser(SS, ["a"], prune=prune)


@pytest.mark.parametrize("max_states", [0, -1])
def test_bad_max_states(max_states):
    with pytest.raises(ValueError, match="max_states must be a positive integer"):
        EarleyParser(SS, ["a"], max_states=max_states)


def test_extreme_but_valid_arguments():
    EarleyParser(SS, ["a"], prune=0.0)
    EarleyParser(SS, ["a"], prune=0.999, max_states=1).step([1.0])
    EarleyParser(SS, ["a", "b", "z"]).step([1.0, 0.0, 0.0])  # extra symbols are fine


def test_alphabet_errors():
    with pytest.raises(GrammarError, match="'meet'") as info:
        EarleyParser(ROOM, ("enter", "exit"))
    assert "not in the alphabet" in str(info.value)
    with pytest.raises(GrammarError, match="'unload'"):
        EarleyParser(load_grammar(GRAMMAR_DIR / "delivery.scfg"),
                     tuple(a for a in VIRAT_ALPHABET if a != "unload"))
    with pytest.raises(ValueError, match="more than once") as info:
        EarleyParser(ROOM, ("enter", "meet", "exit", "meet"))
    assert "meet" in str(info.value)
    with pytest.raises(ValueError, match="empty"):
        EarleyParser(ROOM, ())
    with pytest.raises(ValueError, match="alphabet"):
        EarleyParser(ROOM)
    compiled = CompiledGrammar(ROOM, ROOM_ALPHABET)
    assert EarleyParser(compiled).alphabet == ROOM_ALPHABET
    assert EarleyParser(compiled, list(ROOM_ALPHABET)).alphabet == ROOM_ALPHABET
    with pytest.raises(ValueError, match="differs"):
        EarleyParser(compiled, ("exit", "meet", "enter"))

