"""Arbitrary and grammar-like text either parses or raises GrammarError, nothing else."""

from __future__ import annotations

import warnings

from hypothesis import given
from hypothesis import strategies as st
from scfg_helpers import parse

from stare.grammar.model import Grammar, GrammarError, GrammarWarning

# ------------------------------------------------------------ robustness

_PIECES = st.sampled_from(
    ["->", "|", "[0.5]", "[1]", "[0.25]", "[0]", "[2]", "[", "]", "#", "\n", "\r\n", " ", "\t",
     "S", "A", "B", "a", "b", "SKIP", "NOISE", "X1", "_", "9", "-", "S -> ", " | ", "\n  | "]
)


def _parses_or_grammar_error(text: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GrammarWarning)
        try:
            grammar = parse(text)
        except GrammarError as error:
            assert error.message
            return
    assert isinstance(grammar, Grammar)
    assert grammar.rules_for("S")


@given(st.lists(_PIECES, max_size=40).map("".join))
def test_grammar_like_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@given(st.lists(st.one_of(_PIECES, st.text(max_size=5)), max_size=30).map(" ".join))
def test_mixed_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@given(st.text())
def test_arbitrary_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@st.composite
def _proper_rule_sets(draw) -> str:
    """Rules whose probabilities sum to 1 per left-hand side, to reach the semantic checks."""
    lines = []
    for lhs in draw(st.lists(st.sampled_from(["S", "A", "B", "C"]), min_size=1, unique=True)):
        bodies = draw(st.lists(
            st.lists(st.sampled_from(["S", "A", "B", "C", "a", "b", "SKIP"]), min_size=1,
                     max_size=3),
            min_size=1, max_size=3,
        ))
        weights = draw(st.lists(st.integers(1, 9), min_size=len(bodies), max_size=len(bodies)))
        alternatives = [f"{' '.join(body)} [{w / sum(weights)!r}]"
                        for body, w in zip(bodies, weights, strict=True)]
        lines.append(f"{lhs} -> " + "\n   | ".join(alternatives))
    return "\n".join(lines)


@given(_proper_rule_sets())
def test_random_proper_rule_sets_parse_or_raise_grammar_error(text):
    _parses_or_grammar_error(text)

