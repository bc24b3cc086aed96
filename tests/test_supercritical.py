"""The opt-in for supercritical grammars (the thesis's colour block, spectral radius 1.4)."""

from __future__ import annotations

import math

import pytest

from stare.grammar.model import GrammarError
from stare.grammar.reader import load_grammar, parse_grammar
from stare.parsing.earley import EarleyParser

BLOCK = "S -> R [1.0]\nR -> R R [0.7] | r [0.29] | SKIP [0.01]\n"


def test_refused_without_the_opt_in_with_how_to_opt_in():
    with pytest.raises(GrammarError) as caught:
        parse_grammar(BLOCK, "colour")
    message = str(caught.value)
    assert "spectral radius" in message and "1.4 > 1" in message
    assert "#! allow-supercritical" in message and "allow_supercritical=True" in message
    # What the opt-in would give up: the sentences' mass, (1 - p) / p for this block.
    assert "sum to 0.428571" in message


def test_directive_and_flag_accept_it(tmp_path):
    path = tmp_path / "colour.scfg"
    path.write_text("# the thesis's block, as written\n#! allow-supercritical\n" + BLOCK)
    assert load_grammar(path).name == "colour"
    assert parse_grammar(BLOCK, "colour", allow_supercritical=True).rules
    plain = tmp_path / "plain.scfg"
    plain.write_text(BLOCK)
    with pytest.raises(GrammarError, match="inconsistent"):
        load_grammar(plain)


def test_unknown_directive_is_an_error_at_its_line():
    with pytest.raises(GrammarError, match="unknown directive") as caught:
        parse_grammar("# ok\n#! allow-supercriticl\n" + BLOCK, "colour")
    assert caught.value.line == 2


def test_closed_form_block_counts_finite_runs_only():
    """The block's lengths are improper: P(M < inf) = (1 - p) / p = 3/7, which is the
    first column's next-symbol mass before renormalisation; one run of r is then a whole
    sentence with probability P(M = 1) leaf(r) = 0.3 * (0.29 + 0.01 / 2) / 0.3."""
    grammar = parse_grammar(BLOCK, "colour", allow_supercritical=True)
    parser = EarleyParser(grammar, ["r", "g"], prune=0.0)
    nxt, end = parser.next_symbol_distribution()
    assert end == 0.0 and nxt.sum() == pytest.approx(1.0)
    assert nxt[0] == pytest.approx(0.295 / 0.3)
    parser.step([1.0, 0.0])
    assert math.exp(parser.prefix_log_likelihood) == pytest.approx(0.295 / 0.7)
    assert math.exp(parser.sentence_log_likelihood()) == pytest.approx(0.295)
