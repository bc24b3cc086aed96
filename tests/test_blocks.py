"""The closed forms for blocks against the literal grammar.

The parser treats ``X -> X X | leaves`` nonterminals as segments with a Catalan
length distribution, and right-linear ``X -> l X | l`` ones with a shared leaf mix
as segments with a geometric one (stare.grammar.blocks); these tests check that this
changes no number:
the tables against direct sums, and whole parses against the independent
reference DP of tests/reference/, which knows nothing about blocks.
"""

import math

import numpy as np
import pytest
from reference import inside, prefix, random_likelihoods
from scipy.special import comb

from stare.grammar.blocks import geometric_length_tables, length_tables, log_length_pmf, total_mass
from stare.grammar.compiled import CompiledGrammar, find_blocks, find_geometric_blocks
from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser

ALPHABET = ("a", "b", "c")


def _catalan_pmf(p, m):
    return comb(2 * (m - 1), m - 1, exact=True) / m * p ** (m - 1) * (1 - p) ** m


@pytest.mark.parametrize("p", [0.1, 0.3, 0.45, 0.5])
def test_length_pmf_matches_catalan_numbers(p):
    m = np.arange(1, 40)
    expected = np.array([_catalan_pmf(p, int(x)) for x in m])
    np.testing.assert_allclose(np.exp(log_length_pmf(p, m)), expected, rtol=1e-12)


def _log_pmf_by_recurrence(p, size):
    """log P(M = m) from the ratio P(M = m+1) / P(M = m) = 2 (2m - 1) / (m + 1) p (1 - p)."""
    out = np.full(size, -np.inf)
    out[1] = math.log1p(-p)
    for m in range(1, size - 1):
        out[m + 1] = out[m] + math.log(2 * (2 * m - 1) / (m + 1) * p * (1 - p))
    return out


@pytest.mark.parametrize("p", [0.05, 0.3, 0.45, 0.49, 0.499, 0.5])
def test_survival_is_the_tail_sum_without_cancellation(p):
    log_pmf, log_surv = length_tables(p, 400)
    assert log_pmf[0] == -math.inf
    assert log_surv[0] == pytest.approx(math.log(total_mass(p)), abs=1e-12)
    np.testing.assert_allclose(log_pmf[1:], _log_pmf_by_recurrence(p, 400)[1:], rtol=1e-10)
    if p > 0.495:
        # (Near) critical: the tail is heavy (about m^-1/2), so 1 - CDF loses nothing.
        cdf = np.cumsum(np.exp(log_pmf))
        np.testing.assert_allclose(np.exp(log_surv), 1.0 - cdf, rtol=1e-9)
        return
    # Subcritical: far in the tail P(M > m) is tiny; compare with a long direct sum.
    far = _log_pmf_by_recurrence(p, 60_000)
    for m in (1, 10, 100, 399):
        direct = np.logaddexp.reduce(far[m + 1:])
        assert log_surv[m] == pytest.approx(direct, rel=1e-9, abs=1e-9)


def test_find_blocks_only_takes_the_pure_idiom():
    g = parse_grammar(
        "S -> A B [0.5] | C [0.5]\n"
        "A -> A A [0.5] | a [0.4] | SKIP [0.1]\n"
        "B -> B B [0.3] | b [0.7]\n"
        "C -> C C [0.3] | c [0.6] | A [0.1]\n",  # a unit leaf: not a block
        "g",
    )
    assert set(find_blocks(g)) == {"A", "B"}
    compiled = CompiledGrammar(g, ALPHABET)
    assert compiled.n_blocks == 2
    assert all(r.lhs not in ("A", "B") for r in compiled.rules)


GRAMMARS = {
    "start-is-block": "S -> S S [0.3] | a [0.5] | SKIP [0.2]",
    "critical-start": "S -> S S [0.5] | a [0.3] | b [0.2]",
    "sequence": "S -> A B [0.6] | A [0.4]\nA -> A A [0.45] | a [0.35] | SKIP [0.2]\n"
                "B -> B B [0.2] | b [0.8]",
    "unit-to-block": "S -> A [0.3] | A C [0.7]\nA -> A A [0.5] | a [0.5]\nC -> c [0.6] | C A [0.4]",
    "block-in-middle": "S -> a B c [1.0]\nB -> B B [0.4] | b [0.3] | SKIP [0.3]",
    # Geometric blocks: continuing and final leaves in the same proportions.
    "geometric-start": "S -> a S [0.6] | SKIP S [0.2] | a [0.15] | SKIP [0.05]",
    "geometric-sequence": "S -> A B [0.7] | B [0.3]\nA -> a A [0.5] | a [0.5]\n"
                          "B -> b B [0.32] | c B [0.48] | b [0.08] | c [0.12]",
    "geometric-and-binary": "S -> A C [1.0]\nA -> a A [0.45] | SKIP A [0.45] | a [0.05] | "
                            "SKIP [0.05]\nC -> C C [0.3] | c [0.7]",
    "geometric-in-middle": "S -> b W b [0.6] | W [0.4]\nW -> c W [0.9] | c [0.1]",
}


@pytest.mark.parametrize("name", sorted(GRAMMARS))
def test_block_grammars_match_the_reference_exactly(name, rng):
    g = parse_grammar(GRAMMARS[name], name)
    assert find_blocks(g) or find_geometric_blocks(g)
    for _ in range(4):
        lik = random_likelihoods(rng, 7, len(ALPHABET))
        parser = EarleyParser(g, ALPHABET, prune=0)
        for t in range(len(lik)):
            parser.step(lik[t])
            seen = lik[: t + 1]
            for got, want in ((parser.prefix_log_likelihood, prefix(g, ALPHABET, seen)),
                              (parser.sentence_log_likelihood(), inside(g, ALPHABET, seen))):
                if want == 0.0:
                    assert got == -math.inf
                else:
                    assert math.exp(got) == pytest.approx(want, rel=1e-10)
            nxt, end = parser.next_symbol_distribution()
            if math.isfinite(parser.prefix_log_likelihood):
                assert nxt.sum() + end == pytest.approx(1.0, abs=1e-12)


def test_geometric_tables_are_the_geometric_distribution():
    p = 0.85
    log_pmf, log_surv = geometric_length_tables(p, 300)
    m = np.arange(1, 300)
    assert log_pmf[0] == -math.inf and log_surv[0] == 0.0
    np.testing.assert_allclose(np.exp(log_pmf[1:]), p ** (m - 1) * (1 - p), rtol=1e-12)
    np.testing.assert_allclose(np.exp(log_surv[1:]), p ** m, rtol=1e-12)
    # The survival function is the tail sum of the pmf.
    assert math.exp(log_surv[10]) == pytest.approx(np.exp(log_pmf[11:]).sum(), rel=1e-9)


def test_find_geometric_blocks_only_takes_the_shared_mix():
    g = parse_grammar(
        "S -> A B [0.3] | C [0.3] | D [0.4]\n"
        "A -> a A [0.765] | SKIP A [0.085] | a [0.135] | SKIP [0.015]\n"  # 9:1 both ways
        "B -> b B [0.80] | SKIP B [0.05] | b [0.13] | SKIP [0.02]\n"      # mixes differ
        "C -> c C [0.5] | c [0.3] | a [0.2]\n"                            # leaf sets differ
        "D -> a D [0.5] | A [0.5]\n",                                     # not a leaf
        "g",
    )
    assert set(find_geometric_blocks(g)) == {"A"}
    p, leaves = find_geometric_blocks(g)["A"]
    assert p == pytest.approx(0.85) and dict(leaves) == {"a": 0.135, "SKIP": 0.015}
    compiled = CompiledGrammar(g, ALPHABET)
    assert compiled.n_blocks == 1 and compiled.block_geometric.tolist() == [True]
    assert all(r.lhs != "A" for r in compiled.rules)


def test_long_geometric_block_stays_one_state():
    # S -> a S [0.9] | a [0.1] on a^n: prefix P(M >= n) = 0.9^(n-1), sentence P(M = n).
    g = parse_grammar("S -> a S [0.9] | a [0.1]", "geo")
    parser = EarleyParser(g, ("a",), prune=0)
    n = 3000
    for _ in range(n):
        parser.step([1.0])
    assert parser.prefix_log_likelihood == pytest.approx((n - 1) * math.log(0.9), rel=1e-10)
    assert parser.sentence_log_likelihood() == pytest.approx(
        (n - 1) * math.log(0.9) + math.log(0.1), rel=1e-10)
    assert parser.n_states <= 2


def test_long_critical_block_has_its_closed_form():
    # S -> S S [0.5] | a [0.5] on a^n with all-ones likelihoods: the prefix
    # probability is P(M >= n) and the sentence probability P(M = n).
    g = parse_grammar("S -> S S [0.5] | a [0.5]", "crit")
    parser = EarleyParser(g, ("a",), prune=0)
    n = 5000
    for _ in range(n):
        parser.step([1.0])
    log_pmf, log_surv = length_tables(0.5, n + 1)
    assert parser.sentence_log_likelihood() == pytest.approx(log_pmf[n], rel=1e-10)
    assert parser.prefix_log_likelihood == pytest.approx(log_surv[n - 1], rel=1e-10)
    assert parser.n_states <= 2


@pytest.mark.parametrize("name", sorted(GRAMMARS))
def test_viterbi_of_block_grammars_is_the_brute_force_best(name, rng):
    # viterbi_parse rewrites blocks left-linear; the score and the tree it
    # returns must still be the best derivation of the original grammar.
    from reference import derivation_log_prob, viterbi_brute
    from test_viterbi import as_tuple

    from stare.parsing.viterbi.search import viterbi_parse

    g = parse_grammar(GRAMMARS[name], name)
    for _ in range(4):
        lik = random_likelihoods(rng, 6, len(ALPHABET), missing_prob=0.0)
        result = viterbi_parse(g, ALPHABET, lik, prune=0)
        best, _ = viterbi_brute(g, ALPHABET, lik)
        if best == -math.inf:
            assert result.log_probability == -math.inf
            continue
        assert result.log_probability == pytest.approx(best, rel=1e-10)
        score = derivation_log_prob(g, ALPHABET, lik, as_tuple(result.tree))
        assert score == pytest.approx(best, rel=1e-10)
