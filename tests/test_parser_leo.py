"""Leo's right-recursion entries (stare.parsing.leo) change no number.

Random grammars with right recursion (direct and through a second nonterminal),
mixed with left recursion, unit rules and unit cycles, are parsed exactly and
compared with the reference DPs on short inputs, and with the literal chain
(the Leo entries switched off) on inputs long enough for collection to run.
"""

import math

import numpy as np
import pytest
from parser_helpers import check_against_reference
from reference import (
    derivation_log_prob,
    g,
    random_grammar,
    random_likelihoods,
    viterbi_brute,
)

import stare.parsing.chart as chart
import stare.parsing.small as small
from stare.grammar.model import SKIP, expectation_matrix, spectral_radius
from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser
from stare.parsing.store import EMPTY_F, EMPTY_I
from stare.parsing.viterbi.search import viterbi_parse

ALPHABET = ("a", "b")
RR = parse_grammar("S -> A S [0.9] | A [0.1]\nA -> a [0.5] | b [0.5]\n", "rr")

# Candidate right-hand sides per nonterminal; each draw keeps a random subset
# (always the first, which is productive) with Dirichlet weights.
_CANDIDATES = {
    "S": [("A",), ("A", "S"), ("A", "B", "S"), ("T",), ("B", "T"), ("a", "S"), ("S", "A"),
          ("A", "A", "T")],
    "T": [("b",), ("B", "S"), ("A", "T"), ("S",), ("T", "B"), (SKIP, "T"), ("S", "S")],
    "A": [("a",), ("b",), ("A", "a"), (SKIP,), ("B",), ("a", "A")],
    "B": [("b",), ("a", "b"), ("B", "B"), ("A",), ("b", "S")],
}
# Chains of one-step actions: right recursion through S and T (directly, mutually and
# through the unit cycle S -> T -> S), several labels per step. Spans stay unambiguous,
# which is where the entries apply: left recursion or actions of several lengths give
# every origin its own hypothesis, which no construction can merge.
_CHAINS = {
    "S": [("A",), ("A", "S"), ("B", "T"), ("T",), ("a", "S")],
    "T": [("b",), ("B", "S"), ("S",), ("A", "T"), ("a", "T")],
    "A": [("a",), ("b",), (SKIP,)],
    "B": [("b",), ("a",), ("A",)],
}


def right_recursive_grammar(rng, candidates=_CANDIDATES):
    """A random consistent grammar over a, b whose S (and often T) recurse on the right."""
    while True:
        lines = []
        for x, rhss in candidates.items():
            keep = [rhss[0]] + [r for r in rhss[1:] if rng.random() < 0.45]
            if x == "S" and ("A", "S") not in keep:
                keep.append(("A", "S"))
            for rhs, w in zip(keep, rng.dirichlet([2.0] + [1.0] * (len(keep) - 1)), strict=True):
                lines.append(f"{x} -> {' '.join(rhs)} {float(w)!r}")
        grammar = g(*lines, name="right")
        used = {s for r in grammar.rules for s in r.rhs} | {"S"}
        if {"T", "B"} - used:
            continue
        if spectral_radius(expectation_matrix(grammar)) < 0.95:
            return grammar


def as_tuple(tree):
    """ParseTree -> the reference's nested tuples (symbol, start, end, children)."""
    out = {}
    for node in reversed(list(tree._walk())):
        out[id(node)] = (node.symbol, node.start, node.end,
                         tuple(out[id(c)] for c in node.children))
    return out[id(tree)]


def _no_leo(monkeypatch):
    def none(g, *args):
        return EMPTY_I.reshape(0, 3), EMPTY_F.reshape(0, g.n_nonterminals)
    monkeypatch.setattr(chart, "leo_entries", none)
    monkeypatch.setattr(small, "leo_entries", none)  # the small-chart step's column finish


def _outputs(grammar, lik, prune=0.0, **kw):
    parser = EarleyParser(grammar, ALPHABET, prune=prune, keep_history=False, **kw)
    out, leo = [], 0
    for row in lik:
        parser.step(row)
        nxt, end = parser.next_symbol_distribution()
        out.append((parser.prefix_log_likelihood, parser.sentence_log_likelihood(), *nxt, end))
        leo = max(leo, parser._chart.n_leo)
    return np.array(out), leo, parser


def test_right_recursive_grammars_equal_the_reference():
    rng = np.random.default_rng(1991)
    used = 0
    for _ in range(40):
        grammar = right_recursive_grammar(rng)
        lik = random_likelihoods(rng, int(rng.integers(3, 8)), 2, zero_prob=0.1)
        check_against_reference(grammar, ALPHABET, lik)
        used += _outputs(grammar, lik)[1] > 0
    assert used >= 10, used  # left recursion on S or T (S -> S A) rules the entries out


def test_random_grammars_with_leo_equal_the_reference():
    rng = np.random.default_rng(16)
    for _ in range(30):
        grammar = random_grammar(rng, int(rng.integers(2, 5)), ALPHABET, max_extra=3,
                                 unit_cycle=None)
        check_against_reference(grammar, ALPHABET, random_likelihoods(rng, 6, 2))


def _close(a, b, rel):
    finite = np.isfinite(a)
    assert (finite == np.isfinite(b)).all() and (a[~finite] == b[~finite]).all()
    assert np.allclose(a[finite], b[finite], rtol=rel, atol=1e-300), np.abs(a - b).max()


@pytest.mark.parametrize("kw", [dict(), dict(prune=1e-6, max_states=4)])
def test_leo_equals_the_literal_chain_on_long_inputs(monkeypatch, kw):
    """100 steps: collection runs, Leo entries are composed and dropped; every output of
    every step equals the literal chain's (with a beam too: it keeps the same states), and
    the Leo chart holds fewer columns."""
    rng = np.random.default_rng(5)
    used = 0
    for _ in range(5):
        grammar = right_recursive_grammar(rng, _CHAINS)
        lik = random_likelihoods(rng, 100, 2, zero_prob=0.0, missing_prob=0.05)
        leo, n_leo, p_leo = _outputs(grammar, lik, **kw)
        with monkeypatch.context() as m:
            _no_leo(m)
            literal, none, p_lit = _outputs(grammar, lik, **kw)
        assert none == 0
        _close(leo, literal, 1e-9)
        assert p_leo.n_live_origins <= p_lit.n_live_origins
        used += n_leo > 0
    assert used == 5, used


def test_right_recursion_stays_bounded_and_matches_the_closed_form():
    """S -> A S | A on 400 soft steps: prefix (n-1) ln 0.9 + sum ln(0.5 (L_a + L_b)); the
    literal chain would keep all 400 columns live."""
    rng = np.random.default_rng(3)
    lik = rng.uniform(0.01, 1.0, (400, 2))
    parser = EarleyParser(RR, ALPHABET, keep_history=False)
    live = []
    for t, row in enumerate(lik, 1):
        parser.step(row)
        want = (t - 1) * math.log(0.9) + np.log(0.5 * lik[:t].sum(axis=1)).sum()
        assert abs(parser.prefix_log_likelihood - want) <= 1e-12 * abs(want)
        want_end = want + math.log(0.1)
        assert abs(parser.sentence_log_likelihood() - want_end) <= 1e-12 * abs(want_end)
        live.append(parser.n_live_origins)
    assert max(live) <= 70 and parser._chart.n_store <= 200


# ------------------------------------------------------------------- Viterbi jumps
def test_viterbi_with_jumps_equals_the_reference_on_right_recursive_grammars():
    """Best derivations (stare.parsing.viterbi.leo) against the max-product DP; the tree
    rebuilt across the jumps is a derivation with the reported score."""
    rng = np.random.default_rng(91)
    for i in range(40):
        grammar = right_recursive_grammar(rng, _CHAINS if i % 2 else _CANDIDATES)
        lik = random_likelihoods(rng, int(rng.integers(1, 8)), 2, zero_prob=0.1)
        result = viterbi_parse(grammar, ALPHABET, lik, prune=0.0)
        score, _ = viterbi_brute(grammar, ALPHABET, lik)
        assert math.isclose(result.log_probability, score, rel_tol=1e-9) or (
            result.log_probability == score), (str(grammar), result.log_probability, score)
        if result.tree is not None:
            got = derivation_log_prob(grammar, ALPHABET, lik, as_tuple(result.tree))
            assert math.isclose(got, score, rel_tol=1e-9)


def test_viterbi_right_recursion_is_linear_and_exact():
    """3,000 soft steps of S -> A S | A: the best parse is the closed form, and the tree
    (3,000 nested S) is rebuilt from the jumps."""
    lik = np.random.default_rng(7).uniform(0.01, 1.0, (3000, 2))
    result = viterbi_parse(RR, ALPHABET, lik)
    want = 2999 * math.log(0.9) + math.log(0.1) + np.log(0.5 * lik.max(axis=1)).sum()
    assert result.log_probability == pytest.approx(want, rel=1e-12)
    assert result.symbols == tuple(np.array(ALPHABET)[lik.argmax(axis=1)])
    got = derivation_log_prob(RR, ALPHABET, lik, as_tuple(result.tree))
    assert got == pytest.approx(want, rel=1e-12)
